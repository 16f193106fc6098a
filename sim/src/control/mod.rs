//! The onboard controllers, as the firmware runs them on every 1 kHz tick: the cascaded PID
//! controller (`stabilizer.controller = 1`) and the Mellinger controller (`= 2`). They turn a
//! [`Setpoint`] and the state estimate into four motor commands.

pub mod mellinger;
pub mod pid;

use nalgebra::Vector3;

/// How the vertical axis is commanded in an attitude setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Vertical {
    /// Raw thrust command, 0..65535 per motor.
    Thrust(f64),
    /// Hold this height, m.
    Height(f64),
    /// Climb at this rate, m/s.
    Rate(f64),
}

/// What the commander asks of the controller on one tick (world frame; angles in degrees and
/// rates in degrees per second, as the firmware keeps them). Angles follow the right-hand rule
/// about the world axes: roll about x (right side down positive), pitch about y (nose down
/// positive), yaw about z (counter-clockwise positive). The CRTP decoders map the firmware's
/// legacy sign conventions onto these.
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
    /// Track a velocity (and hold height `z` when given, instead of the vertical velocity).
    Velocity {
        /// Velocity, m/s; x and y in the body's yaw frame when `body` is true.
        v: Vector3<f64>,
        /// Whether `v`'s x and y are in the yaw-aligned body frame.
        body: bool,
        /// Yaw rate, deg/s.
        yaw_rate: f64,
        /// Height to hold instead of the vertical velocity.
        z: Option<f64>,
    },
    /// Attitude with thrust, height hold or climb rate (legacy RPYT, z-distance, alt-hold,
    /// manual, and the watchdog's level-out).
    Attitude {
        /// Roll, degrees.
        roll: f64,
        /// Pitch, degrees.
        pitch: f64,
        /// Yaw rate, deg/s.
        yaw_rate: f64,
        /// The vertical command.
        vertical: Vertical,
    },
}

impl Setpoint {
    /// True when every number in it is finite.
    pub fn is_finite(&self) -> bool {
        let v = |x: &Vector3<f64>| x.iter().all(|c| c.is_finite());
        match self {
            Setpoint::Off => true,
            Setpoint::Position {
                p,
                v: vel,
                a,
                yaw_deg,
            } => v(p) && v(vel) && v(a) && yaw_deg.is_finite(),
            Setpoint::Velocity {
                v: vel,
                yaw_rate,
                z,
                ..
            } => v(vel) && yaw_rate.is_finite() && z.is_none_or(f64::is_finite),
            Setpoint::Attitude {
                roll,
                pitch,
                yaw_rate,
                vertical,
            } => {
                let vert = match vertical {
                    Vertical::Thrust(x) | Vertical::Height(x) | Vertical::Rate(x) => *x,
                };
                [*roll, *pitch, *yaw_rate, vert]
                    .iter()
                    .all(|x| x.is_finite())
            }
        }
    }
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
