//! Output modes: how each drone's commanded acceleration u becomes a setpoint.
//!
//! - `full-state`: a reference state integrated from u (position, velocity, acceleration = u),
//!   for the Mellinger controller, which uses the feed-forward.
//! - `velocity`: the reference velocity, as velocity-world setpoints.
//! - `attitude`: the paper's cascade, thrust and attitude from u (formation-law.md), sent as
//!   roll / pitch / yaw-rate / thrust through a thrust map.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Standard gravity, m/s^2.
pub const G: f64 = 9.81;

/// How setpoints are sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OutputMode {
    /// Full-state setpoints from a reference integrated from u.
    #[default]
    FullState,
    /// Velocity-world setpoints.
    Velocity,
    /// Roll, pitch, yaw rate and thrust.
    Attitude,
}

impl OutputMode {
    /// The onboard controller the mode needs (stabilizer.controller): Mellinger for
    /// full-state (it uses the feed-forward), PID otherwise (Mellinger has no velocity mode).
    pub fn controller(self) -> u8 {
        match self {
            OutputMode::FullState => 2,
            OutputMode::Velocity | OutputMode::Attitude => 1,
        }
    }
}

/// The reference state of one drone, integrated from u with a zero-order hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceState {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
}

impl ReferenceState {
    /// Advances by `dt` under `u` (exact for constant u).
    pub fn advance(&mut self, u: &Vector3<f64>, dt: f64) {
        self.p += self.v * dt + u * (0.5 * dt * dt);
        self.v += u * dt;
    }

    /// The state `dt` ahead under `u`: the full-state setpoint, anchored at the measured state
    /// every tick so that the drone executes u and the law closes the loop.
    pub fn ahead(&self, u: &Vector3<f64>, dt: f64) -> ReferenceState {
        let mut r = *self;
        r.advance(u, dt);
        r
    }

    /// The state `window` s ahead under the commands sent in the last `window` s, `newest`
    /// first, each with how long it held, s (before the oldest given: none), exact for the
    /// double integrator. Each command counts for the time it was in force, not for the whole
    /// window: carrying the state by the last command alone multiplies it by `window / dt`,
    /// and a law whose gain times the window exceeds 1 then chatters tick to tick (seen on
    /// the point-mass quadrotor at 30 ms of link latency: its vertical command swung between
    /// the airframe's limits every tick).
    pub fn carried<'a>(
        &self,
        newest: impl IntoIterator<Item = (&'a Vector3<f64>, f64)>,
        window: f64,
    ) -> ReferenceState {
        let mut r = *self;
        // No window (or not a number): where it was.
        let window = if window > 0.0 { window } else { 0.0 };
        r.p += self.v * window;
        let (mut after, mut left) = (0.0, window);
        for (u, held) in newest {
            if left <= 0.0 {
                break;
            }
            let held = if held > 0.0 { held.min(left) } else { 0.0 };
            r.p += u * (held * (after + 0.5 * held));
            r.v += u * held;
            after += held;
            left -= held;
        }
        r
    }
}

/// The accelerations an airframe can execute; the law's u is clipped to them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AccelLimits {
    /// Largest horizontal acceleration, m/s^2.
    pub horizontal: f64,
    /// Largest upward acceleration, m/s^2.
    pub up: f64,
    /// Largest downward acceleration, m/s^2.
    pub down: f64,
}

impl Default for AccelLimits {
    /// A Crazyflie 2.1: about 30 degrees of tilt, and thrust-to-weight near 2.
    fn default() -> Self {
        AccelLimits {
            horizontal: 6.0,
            up: 5.0,
            down: 5.0,
        }
    }
}

impl AccelLimits {
    /// `u` clipped to the limits, and whether it had to be.
    pub fn apply(&self, u: &Vector3<f64>) -> (Vector3<f64>, bool) {
        let mut out = *u;
        let h = u.xy().norm();
        let mut clipped = false;
        if h > self.horizontal {
            out.x *= self.horizontal / h;
            out.y *= self.horizontal / h;
            clipped = true;
        }
        if out.z > self.up || out.z < -self.down {
            out.z = out.z.clamp(-self.down, self.up);
            clipped = true;
        }
        (out, clipped)
    }
}

/// PWM to thrust of one motor: F = a pwm^2 + b pwm + c (N), and its inverse.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThrustMap {
    /// Vehicle mass, kg.
    pub mass: f64,
    /// N per pwm^2.
    pub a: f64,
    /// N per pwm.
    pub b: f64,
    /// N.
    pub c: f64,
}

impl Default for ThrustMap {
    /// The Crazyflie 2.1 (29 g) with Förster's curve.
    fn default() -> Self {
        ThrustMap {
            mass: 0.029,
            a: 2.130295e-11,
            b: 1.032633e-6,
            c: 5.484560e-4,
        }
    }
}

impl ThrustMap {
    /// The per-motor PWM that gives a total thrust of `newtons`, clamped to 10 001..60 000
    /// (the firmware caps RPYT thrust at 60 000).
    pub fn pwm(&self, newtons: f64) -> u16 {
        let f = newtons / 4.0;
        let disc = self.b * self.b - 4.0 * self.a * (self.c - f);
        let pwm = if disc > 0.0 && self.a > 0.0 {
            (-self.b + disc.sqrt()) / (2.0 * self.a)
        } else {
            f / self.b.max(1e-12)
        };
        pwm.clamp(10001.0, 60000.0) as u16
    }
}

/// The attitude setpoint for acceleration `u` at yaw `psi` (rad): (roll deg, pitch deg,
/// thrust N), by formation-law.md's formula. Roll and pitch are right-handed about x and y
/// (pitch positive = nose down), the convention crazyflie-lib's `setpoint_rpyt` takes.
pub fn attitude(u: &Vector3<f64>, psi: f64, mass: f64) -> (f64, f64, f64) {
    let (s, c) = psi.sin_cos();
    let uz_g = (u.z + G).max(0.1);
    let thrust = mass * (u.x * u.x + u.y * u.y + uz_g * uz_g).sqrt();
    let roll = (mass * (u.x * s - u.y * c) / thrust)
        .clamp(-1.0, 1.0)
        .asin();
    let pitch = ((u.x * c + u.y * s) / uz_g).atan();
    (roll.to_degrees(), pitch.to_degrees(), thrust)
}

/// The setpoint a drone is sent, exactly as it goes on the air (crazyflie-lib's f32 and u16
/// fields); recordings keep it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Setpoint {
    /// Full-state: position, velocity, acceleration (identity attitude, zero rates).
    FullState {
        /// m.
        p: [f32; 3],
        /// m/s.
        v: [f32; 3],
        /// m/s^2.
        a: [f32; 3],
    },
    /// Velocity in the world frame, zero yaw rate.
    VelocityWorld {
        /// m/s.
        v: [f32; 3],
    },
    /// Roll, pitch (degrees), zero yaw rate, thrust (PWM).
    Rpyt {
        /// deg.
        roll: f32,
        /// deg.
        pitch: f32,
        /// 0..65535.
        thrust: u16,
    },
}

/// The setpoint that carries `u` in `mode` for a drone at `state`: the full-state reference
/// `reference` (the state itself when none), the velocity `v + u / velocity_gain`, or the
/// attitude and thrust of u through `thrust`.
pub fn setpoint(
    mode: OutputMode,
    u: &Vector3<f64>,
    state_p: &Vector3<f64>,
    state_v: &Vector3<f64>,
    reference: Option<ReferenceState>,
    velocity_gain: f64,
    thrust: &ThrustMap,
) -> Setpoint {
    let f3 = |v: &Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
    match mode {
        OutputMode::FullState => {
            let r = reference.unwrap_or(ReferenceState {
                p: *state_p,
                v: *state_v,
            });
            Setpoint::FullState {
                p: f3(&r.p),
                v: f3(&r.v),
                a: f3(u),
            }
        }
        OutputMode::Velocity => Setpoint::VelocityWorld {
            v: f3(&(state_v + u / velocity_gain)),
        },
        OutputMode::Attitude => {
            let (roll, pitch, newtons) = attitude(u, 0.0, thrust.mass);
            Setpoint::Rpyt {
                roll: roll as f32,
                pitch: pitch as f32,
                thrust: thrust.pwm(newtons),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_is_carried_under_each_command_for_the_time_it_held() {
        let s = ReferenceState {
            p: Vector3::new(0.0, 0.0, 1.0),
            v: Vector3::new(0.2, 0.0, 0.0),
        };
        let dt = 0.01;
        let x = |a: f64| Vector3::new(a, 0.0, 0.0);
        // One command throughout: the same as holding it.
        let same = [x(2.0); 8];
        let held = s.ahead(&x(2.0), 0.065);
        fn each(us: &[Vector3<f64>], dt: f64) -> impl Iterator<Item = (&Vector3<f64>, f64)> {
            us.iter().map(move |u| (u, dt))
        }
        let c = s.carried(each(&same, dt), 0.065);
        assert!((c.p - held.p).norm() < 1e-12 && (c.v - held.v).norm() < 1e-12);
        // Stepping through the commands oldest first gives the same.
        let seq = [x(1.0), x(-3.0), x(0.5), x(4.0)]; // newest first
        let mut r = s;
        r.advance(&seq[3], 0.005);
        for u in seq[..3].iter().rev() {
            r.advance(u, dt);
        }
        let c = s.carried(each(&seq, dt), 0.035);
        assert!((c.p - r.p).norm() < 1e-12 && (c.v - r.v).norm() < 1e-12);
        // Commands that swing tick to tick cancel out instead of being multiplied.
        let swing = [x(5.0), x(-5.0), x(5.0), x(-5.0), x(5.0), x(-5.0)];
        assert!((s.carried(each(&swing, dt), 0.06).v - s.v).norm() < 1e-12);
        // No window, a negative one or none at all: where it was.
        for w in [0.0, -1.0, f64::NAN] {
            assert_eq!(s.carried(each(&same, dt), w), s);
        }
        // Fewer commands than the window: none before them (the one given held for the last
        // tick of the window).
        let c = s.carried(each(&[x(1.0)], dt), 0.05);
        assert!((c.v.x - 0.21).abs() < 1e-12);
        assert!((c.p.x - (0.2 * 0.05 + 0.01 * 0.005)).abs() < 1e-12);
        // A command that held longer (ticks skipped after it: a stalled station) counts for
        // all of it.
        let (a, b) = (x(1.0), x(-1.0));
        let c = s.carried([(&a, 0.03), (&b, dt)], 0.04);
        let mut r = s;
        r.advance(&b, dt);
        r.advance(&a, 0.03);
        assert!((c.p - r.p).norm() < 1e-12 && (c.v - r.v).norm() < 1e-12);
    }

    #[test]
    fn setpoints_carry_u_in_each_mode() {
        let (p, v) = (Vector3::new(1.0, 2.0, 1.0), Vector3::new(0.5, 0.0, 0.0));
        let u = Vector3::new(1.0, 0.0, 0.0);
        let m = ThrustMap::default();
        assert_eq!(
            setpoint(OutputMode::FullState, &u, &p, &v, None, 4.0, &m),
            Setpoint::FullState {
                p: [1.0, 2.0, 1.0],
                v: [0.5, 0.0, 0.0],
                a: [1.0, 0.0, 0.0]
            }
        );
        assert_eq!(
            setpoint(OutputMode::Velocity, &u, &p, &v, None, 4.0, &m),
            Setpoint::VelocityWorld {
                v: [0.75, 0.0, 0.0]
            }
        );
        let Setpoint::Rpyt {
            roll,
            pitch,
            thrust,
        } = setpoint(OutputMode::Attitude, &u, &p, &v, None, 4.0, &m)
        else {
            panic!("an attitude setpoint")
        };
        assert!(roll.abs() < 1e-6 && pitch > 5.0 && thrust > 10001);
        let json = serde_json::to_string(&Setpoint::VelocityWorld { v: [1.0, 0.0, 0.0] }).unwrap();
        assert_eq!(json, r#"{"type":"velocity_world","v":[1.0,0.0,0.0]}"#);
    }

    #[test]
    fn hover_and_tilts() {
        let (r, p, t) = attitude(&Vector3::zeros(), 0.0, 0.029);
        assert_eq!((r, p), (0.0, 0.0));
        assert!((t - 0.029 * G).abs() < 1e-12);
        // Accelerate along +x: pitch nose down (positive about y).
        let (r, p, _) = attitude(&Vector3::new(1.0, 0.0, 0.0), 0.0, 0.029);
        assert!(p > 0.0 && r.abs() < 1e-12);
        // Along +y: roll left side down (negative about x).
        let (r, _, _) = attitude(&Vector3::new(0.0, 1.0, 0.0), 0.0, 0.029);
        assert!(r < 0.0);
    }

    #[test]
    fn thrust_map_inverts_the_curve() {
        let m = ThrustMap::default();
        let pwm = m.pwm(0.029 * G);
        let f = m.a * (pwm as f64).powi(2) + m.b * pwm as f64 + m.c;
        assert!((4.0 * f - 0.029 * G).abs() < 1e-4, "pwm {pwm}");
        assert_eq!(m.pwm(100.0), 60000);
        assert_eq!(m.pwm(0.0), 10001);
    }

    #[test]
    fn limits_clip_direction_preserving() {
        let l = AccelLimits::default();
        let (u, c) = l.apply(&Vector3::new(8.0, 6.0, -9.0));
        assert!(c);
        assert!((u.xy().norm() - 6.0).abs() < 1e-12 && (u.x / u.y - 8.0 / 6.0).abs() < 1e-12);
        assert_eq!(u.z, -5.0);
        assert_eq!(
            l.apply(&Vector3::new(1.0, 0.0, 0.0)),
            (Vector3::new(1.0, 0.0, 0.0), false)
        );
    }

    #[test]
    fn reference_integrates_exactly() {
        let mut r = ReferenceState {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
        };
        for _ in 0..100 {
            r.advance(&Vector3::new(1.0, 0.0, 0.0), 0.01);
        }
        assert!((r.p.x - 0.5).abs() < 1e-12 && (r.v.x - 1.0).abs() < 1e-12);
    }
}
