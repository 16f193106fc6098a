//! The firmware's default controller: a cascade of PID loops with the firmware's default
//! gains and limits. Position (100 Hz) gives a velocity setpoint, velocity (100 Hz) gives roll,
//! pitch and thrust, attitude (500 Hz) gives body rates, rates (500 Hz) give the mixer's torque
//! commands in PWM units. Position and velocity loops run in the yaw-aligned frame. The
//! controller ignores velocity and acceleration feed-forward in position mode.

use nalgebra::{Vector2, Vector3};

use super::{Estimate, Setpoint, Vertical};

/// One PID loop: out = kp e + ki int(e) + kd de/dt, integral and output clamped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
    /// Derivative gain.
    pub kd: f64,
    /// Clamp of the integral term's state (0: none).
    pub i_limit: f64,
    /// Clamp of the output (0: none).
    pub out_limit: f64,
    integral: f64,
    prev_error: f64,
}

impl Pid {
    /// A loop with gains and limits; state zero.
    pub const fn new(kp: f64, ki: f64, kd: f64, i_limit: f64, out_limit: f64) -> Self {
        Pid {
            kp,
            ki,
            kd,
            i_limit,
            out_limit,
            integral: 0.0,
            prev_error: 0.0,
        }
    }

    /// One update with error `e` over `dt` seconds.
    pub fn update(&mut self, e: f64, dt: f64) -> f64 {
        self.integral += e * dt;
        if self.i_limit > 0.0 {
            self.integral = self.integral.clamp(-self.i_limit, self.i_limit);
        }
        let d = (e - self.prev_error) / dt;
        self.prev_error = e;
        let out = self.kp * e + self.ki * self.integral + self.kd * d;
        if self.out_limit > 0.0 {
            out.clamp(-self.out_limit, self.out_limit)
        } else {
            out
        }
    }

    /// Clears the state.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.prev_error = 0.0;
    }
}

/// The cascade's gains and limits (firmware defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// x and y position loops (output: m/s).
    pub pos_xy: Pid,
    /// z position loop (output: m/s).
    pub pos_z: Pid,
    /// x and y velocity loops (output: degrees of tilt).
    pub vel_xy: Pid,
    /// z velocity loop (output: thrust / thrust_scale).
    pub vel_z: Pid,
    /// Roll and pitch angle loops (output: deg/s).
    pub att_rp: Pid,
    /// Yaw angle loop (output: deg/s).
    pub att_yaw: Pid,
    /// Roll and pitch rate loops (output: PWM units).
    pub rate_rp: Pid,
    /// Yaw rate loop (output: PWM units).
    pub rate_yaw: Pid,
    /// Thrust at zero vertical-velocity command.
    pub thrust_base: f64,
    /// Thrust per unit of the z velocity loop's output.
    pub thrust_scale: f64,
    /// Smallest thrust while flying.
    pub thrust_min: f64,
    /// Largest roll and pitch, degrees.
    pub rp_limit: f64,
}

impl Default for PidGains {
    fn default() -> Self {
        PidGains {
            pos_xy: Pid::new(2.0, 0.0, 0.0, 5000.0, 1.1),
            pos_z: Pid::new(2.0, 0.5, 0.0, 5000.0, 1.1),
            vel_xy: Pid::new(25.0, 1.0, 0.0, 5000.0, 22.0),
            vel_z: Pid::new(25.0, 15.0, 0.0, 5000.0, 0.0),
            att_rp: Pid::new(6.0, 3.0, 0.0, 20.0, 0.0),
            att_yaw: Pid::new(6.0, 1.0, 0.35, 360.0, 0.0),
            rate_rp: Pid::new(250.0, 500.0, 2.5, 33.3, 0.0),
            rate_yaw: Pid::new(120.0, 16.7, 0.0, 166.7, 0.0),
            thrust_base: 36000.0,
            thrust_scale: 1000.0,
            thrust_min: 20000.0,
            rp_limit: 20.0,
        }
    }
}

/// The controller's state between ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct PidController {
    g: PidGains,
    pos: [Pid; 3],
    vel: [Pid; 3],
    att: [Pid; 3],
    rate: [Pid; 3],
    attitude_sp: Vector3<f64>,
    yaw_sp: f64,
    thrust: f64,
    rate_sp: Vector3<f64>,
    torque: Vector3<f64>,
}

fn wrap_deg(a: f64) -> f64 {
    let mut a = a % 360.0;
    if a > 180.0 {
        a -= 360.0;
    } else if a < -180.0 {
        a += 360.0;
    }
    a
}

impl PidController {
    /// A controller with `gains`, all loops at rest.
    pub fn new(gains: PidGains) -> Self {
        PidController {
            pos: [gains.pos_xy, gains.pos_xy, gains.pos_z],
            vel: [gains.vel_xy, gains.vel_xy, gains.vel_z],
            att: [gains.att_rp, gains.att_rp, gains.att_yaw],
            rate: [gains.rate_rp, gains.rate_rp, gains.rate_yaw],
            g: gains,
            attitude_sp: Vector3::zeros(),
            yaw_sp: 0.0,
            thrust: 0.0,
            rate_sp: Vector3::zeros(),
            torque: Vector3::zeros(),
        }
    }

    fn reset(&mut self) {
        for p in self
            .pos
            .iter_mut()
            .chain(&mut self.vel)
            .chain(&mut self.att)
            .chain(&mut self.rate)
        {
            p.reset();
        }
        self.thrust = 0.0;
        self.torque = Vector3::zeros();
    }

    /// One firmware tick (`tick` counts milliseconds): the four motor commands.
    pub fn update(&mut self, tick: u64, sp: &Setpoint, est: &Estimate) -> [u16; 4] {
        if matches!(sp, Setpoint::Off) {
            self.reset();
            self.yaw_sp = est.rpy_deg.z;
            return [0; 4];
        }
        if tick.is_multiple_of(10) {
            self.position_velocity(sp, est, 0.01);
        }
        if tick.is_multiple_of(2) {
            self.attitude_rate(sp, est, 0.002);
        }
        if self.thrust <= 0.0 {
            // Thrust 0 resets every loop, as the firmware does.
            self.reset();
            self.yaw_sp = est.rpy_deg.z;
            return [0; 4];
        }
        mix(self.thrust, &self.torque)
    }

    fn position_velocity(&mut self, sp: &Setpoint, est: &Estimate, dt: f64) {
        let yaw = est.rpy_deg.z.to_radians();
        let (s, c) = yaw.sin_cos();
        let to_body = |w: Vector2<f64>| Vector2::new(c * w.x + s * w.y, -s * w.x + c * w.y);
        let g = self.g;
        let (v_sp, z_hold): (Option<Vector3<f64>>, Option<f64>) = match *sp {
            Setpoint::Position { p, yaw_deg, .. } => {
                self.yaw_sp = yaw_deg;
                let e = to_body((p - est.p).xy());
                let vx = self.pos[0].update(e.x, dt);
                let vy = self.pos[1].update(e.y, dt);
                let vz = self.pos[2].update(p.z - est.p.z, dt);
                // Back to world for the velocity loop's common frame.
                (
                    Some(Vector3::new(c * vx - s * vy, s * vx + c * vy, vz)),
                    None,
                )
            }
            Setpoint::Velocity { v, body, z, .. } => {
                let v = if body {
                    Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
                } else {
                    v
                };
                (Some(v), z)
            }
            Setpoint::Attitude {
                roll,
                pitch,
                vertical,
                ..
            } => {
                self.attitude_sp.x = roll;
                self.attitude_sp.y = pitch;
                match vertical {
                    Vertical::Thrust(t) => {
                        self.thrust = t;
                        return;
                    }
                    Vertical::Height(z) => (None, Some(z)),
                    Vertical::Rate(vz) => (Some(Vector3::new(0.0, 0.0, vz)), None),
                }
            }
            Setpoint::Off => return,
        };
        let vz_sp = match (z_hold, v_sp) {
            (Some(z), _) => self.pos[2].update(z - est.p.z, dt),
            (None, Some(v)) => v.z,
            (None, None) => 0.0,
        };
        let v_sp = if matches!(sp, Setpoint::Attitude { .. }) {
            None
        } else {
            v_sp
        };
        if let Some(v) = v_sp {
            let e = to_body((v - est.v).xy());
            // Tilt about +y (nose down) accelerates along +x body; about +x (right down)
            // accelerates along -y body.
            self.attitude_sp.y = self.vel[0].update(e.x, dt).clamp(-g.rp_limit, g.rp_limit);
            self.attitude_sp.x = (-self.vel[1].update(e.y, dt)).clamp(-g.rp_limit, g.rp_limit);
        }
        let t = self.vel[2].update(vz_sp - est.v.z, dt) * g.thrust_scale + g.thrust_base;
        self.thrust = t.clamp(g.thrust_min, 65535.0);
    }

    fn attitude_rate(&mut self, sp: &Setpoint, est: &Estimate, dt: f64) {
        let yaw_rate_sp = match *sp {
            Setpoint::Velocity { yaw_rate, .. } | Setpoint::Attitude { yaw_rate, .. } => {
                self.yaw_sp = wrap_deg(self.yaw_sp + yaw_rate * dt);
                None
            }
            _ => None,
        };
        let e_roll = self.attitude_sp.x - est.rpy_deg.x;
        let e_pitch = self.attitude_sp.y - est.rpy_deg.y;
        let e_yaw = wrap_deg(self.yaw_sp - est.rpy_deg.z);
        self.rate_sp = Vector3::new(
            self.att[0].update(e_roll, dt),
            self.att[1].update(e_pitch, dt),
            yaw_rate_sp.unwrap_or_else(|| self.att[2].update(e_yaw, dt)),
        );
        let e = self.rate_sp - est.rates_deg;
        self.torque = Vector3::new(
            self.rate[0].update(e.x, dt),
            self.rate[1].update(e.y, dt),
            self.rate[2].update(e.z, dt),
        );
    }
}

/// The legacy mixer in physical terms: torque commands about x, y, z (PWM units) shared over
/// the four motors; anything above full command is taken off all four.
pub fn mix(thrust: f64, torque: &Vector3<f64>) -> [u16; 4] {
    let (r, p, y) = (torque.x / 2.0, torque.y / 2.0, torque.z);
    let mut m = [
        thrust - r - p + y,
        thrust - r + p - y,
        thrust + r + p + y,
        thrust + r - p - y,
    ];
    let top = m.iter().copied().fold(f64::MIN, f64::max);
    if top > 65535.0 {
        for v in &mut m {
            *v -= top - 65535.0;
        }
    }
    m.map(|v| v.clamp(0.0, 65535.0) as u16)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::physics::quadrotor::{QuadParams, Quadrotor};

    /// The estimate a perfect sensor gives.
    pub(crate) fn perfect(q: &Quadrotor) -> Estimate {
        let s = q.state();
        let (r, p, y) = s.q.euler_angles();
        Estimate {
            p: s.p,
            v: s.v,
            rpy_deg: Vector3::new(r, p, y).map(f64::to_degrees),
            rates_deg: s.w.map(f64::to_degrees),
        }
    }

    fn fly(sp: Setpoint, seconds: f64, start: Vector3<f64>) -> Quadrotor {
        let mut q = Quadrotor::new(QuadParams::default(), start);
        let mut c = PidController::new(PidGains::default());
        for tick in 0..(seconds * 1000.0) as u64 {
            let pwm = c.update(tick, &sp, &perfect(&q));
            q.step(pwm, 0.0005);
            q.step(pwm, 0.0005);
        }
        q
    }

    #[test]
    fn holds_a_position_from_the_ground() {
        let target = Vector3::new(0.3, -0.2, 0.5);
        let q = fly(
            Setpoint::Position {
                p: target,
                v: Vector3::zeros(),
                a: Vector3::zeros(),
                yaw_deg: 0.0,
            },
            6.0,
            Vector3::zeros(),
        );
        let s = q.state();
        assert!((s.p - target).norm() < 0.03, "at {:?}", s.p);
        assert!(s.v.norm() < 0.05 && s.w.norm() < 0.1, "{s:?}");
    }

    #[test]
    fn tracks_a_velocity() {
        let q = fly(
            Setpoint::Velocity {
                v: Vector3::new(0.5, 0.0, 0.0),
                body: false,
                yaw_rate: 0.0,
                z: Some(1.0),
            },
            4.0,
            Vector3::new(0.0, 0.0, 1.0),
        );
        let s = q.state();
        assert!(
            (s.v.x - 0.5).abs() < 0.05 && (s.p.z - 1.0).abs() < 0.05,
            "{s:?}"
        );
    }

    #[test]
    fn motors_off_falls() {
        let q = fly(Setpoint::Off, 0.3, Vector3::new(0.0, 0.0, 1.0));
        assert!(q.state().p.z < 0.65);
    }
}
