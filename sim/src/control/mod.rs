//! The onboard controllers, as the firmware runs them on every 1 kHz tick: the cascaded PID
//! controller (`stabilizer.controller = 1`) and the Mellinger controller (`= 2`). They turn a
//! [`Setpoint`] and the state estimate into four motor commands.

pub mod mellinger;
pub mod pid;

use nalgebra::Vector3;

/// What the commander asks of the controller on one tick (world frame; angles in degrees and
/// rates in degrees per second, as the firmware keeps them; yaw counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setpoint {
    /// Motors off.
    Off,
    /// Hold position (with velocity and acceleration feed-forward where the controller uses
    /// them), at yaw `yaw_deg`.
    Position {
        /// Position, m.
        p: Vector3<f64>,
        /// Velocity feed-forward, m/s.
        v: Vector3<f64>,
        /// Acceleration feed-forward, m/s^2.
        a: Vector3<f64>,
        /// Yaw, degrees.
        yaw_deg: f64,
    },
    /// Track a world-frame velocity (and hold z at `z` when given).
    Velocity {
        /// Velocity, m/s.
        v: Vector3<f64>,
        /// Yaw rate, deg/s.
        yaw_rate: f64,
        /// Height to hold instead of the vertical velocity.
        z: Option<f64>,
    },
    /// Attitude and thrust (legacy RPYT, or the watchdog's level-out with `thrust` None:
    /// keep the height).
    Attitude {
        /// Roll, degrees (right side down positive).
        roll: f64,
        /// Pitch, degrees (nose down positive, i.e. about +y).
        pitch: f64,
        /// Yaw rate, deg/s.
        yaw_rate: f64,
        /// Thrust command 0..65535, or None to hold height `z`.
        thrust: Option<f64>,
        /// Height held when thrust is None.
        z: f64,
    },
}

/// The estimate a controller reads (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// Roll, pitch, yaw in degrees (about x, y, z).
    pub rpy_deg: Vector3<f64>,
    /// Body rates about x, y, z in deg/s.
    pub rates_deg: Vector3<f64>,
}
