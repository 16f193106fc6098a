//! The Mellinger controller (`stabilizer.controller = 2`, Crazyswarm's default), with the
//! firmware's default gains: a geometric controller that uses position, velocity and
//! acceleration feed-forward, which is what makes full-state setpoints meaningful.
//!
//! Desired force F = m (a_ff + g e_z) + kp e_p + kd e_v + ki int(e_p); thrust is F along the
//! body z axis; the desired attitude puts body z along F at the setpoint's yaw; moments come
//! from the rotation error and the body rates. Runs on every 500 Hz tick.

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::pid::mix;
use super::{Estimate, Setpoint, Vertical};
use crate::physics::G;

/// Gains and limits (firmware defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MellingerGains {
    /// Vehicle mass the controller assumes, kg.
    pub mass: f64,
    /// Position gains x, y, z (N/m).
    pub kp: Vector3<f64>,
    /// Velocity gains (N s/m).
    pub kd: Vector3<f64>,
    /// Position integral gains.
    pub ki: Vector3<f64>,
    /// Integral ranges.
    pub i_range: Vector3<f64>,
    /// Rotation error gains about x, y, z.
    pub k_r: Vector3<f64>,
    /// Body-rate gains about x, y, z.
    pub k_w: Vector3<f64>,
    /// Gain on the change of roll and pitch rates.
    pub kd_omega_rp: f64,
    /// PWM per newton of total thrust.
    pub mass_thrust: f64,
    /// Clamp of each moment command.
    pub moment_limit: f64,
}

impl Default for MellingerGains {
    fn default() -> Self {
        MellingerGains {
            mass: 0.029,
            kp: Vector3::new(0.4, 0.4, 1.25),
            kd: Vector3::new(0.2, 0.2, 0.4),
            ki: Vector3::new(0.05, 0.05, 0.05),
            i_range: Vector3::new(2.0, 2.0, 0.4),
            k_r: Vector3::new(70000.0, 70000.0, 60000.0),
            k_w: Vector3::new(20000.0, 20000.0, 12000.0),
            kd_omega_rp: 200.0,
            mass_thrust: 132000.0,
            moment_limit: 32000.0,
        }
    }
}

/// The controller's state between ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct MellingerController {
    g: MellingerGains,
    integral: Vector3<f64>,
    prev_rates: Vector3<f64>,
    yaw_sp: f64,
    thrust: f64,
    moment: Vector3<f64>,
}

fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

impl MellingerController {
    /// A controller at rest.
    pub fn new(gains: MellingerGains) -> Self {
        MellingerController {
            g: gains,
            integral: Vector3::zeros(),
            prev_rates: Vector3::zeros(),
            yaw_sp: 0.0,
            thrust: 0.0,
            moment: Vector3::zeros(),
        }
    }

    /// One firmware tick: the four motor commands.
    pub fn update(&mut self, tick: u64, sp: &Setpoint, est: &Estimate) -> [u16; 4] {
        if matches!(sp, Setpoint::Off) {
            *self = MellingerController::new(self.g);
            self.yaw_sp = est.rpy_deg.z;
            return [0; 4];
        }
        if tick.is_multiple_of(2) {
            self.control(sp, est, 0.002);
        }
        if self.thrust <= 0.0 {
            return [0; 4];
        }
        mix(self.thrust, &self.moment)
    }

    fn control(&mut self, sp: &Setpoint, est: &Estimate, dt: f64) {
        let g = self.g;
        let r = Rotation3::from_euler_angles(
            est.rpy_deg.x.to_radians(),
            est.rpy_deg.y.to_radians(),
            est.rpy_deg.z.to_radians(),
        );
        let z_body = r * Vector3::z();
        let (r_des, thrust_n) = match *sp {
            Setpoint::Attitude {
                roll,
                pitch,
                yaw_rate,
                vertical,
            } => {
                self.yaw_sp += yaw_rate * dt;
                let r_des = Rotation3::from_euler_angles(
                    roll.to_radians(),
                    pitch.to_radians(),
                    self.yaw_sp.to_radians(),
                );
                let t = match vertical {
                    Vertical::Thrust(pwm) => pwm / g.mass_thrust,
                    Vertical::Height(z) => {
                        let e = z - est.p.z;
                        (g.mass * G + g.kp.z * e - g.kd.z * est.v.z) / z_body.z.max(0.5)
                    }
                    Vertical::Rate(vz) => {
                        (g.mass * G + g.kd.z * (vz - est.v.z)) / z_body.z.max(0.5)
                    }
                };
                (r_des, t)
            }
            _ => {
                let (p_sp, v_sp, a_ff, hold_xy) = match *sp {
                    Setpoint::Position { p, v, a, yaw_deg } => {
                        self.yaw_sp = yaw_deg;
                        (p, v, a, false)
                    }
                    Setpoint::Velocity {
                        v,
                        body,
                        yaw_rate,
                        z,
                    } => {
                        self.yaw_sp += yaw_rate * dt;
                        let v = if body {
                            let (s, c) = est.rpy_deg.z.to_radians().sin_cos();
                            Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
                        } else {
                            v
                        };
                        let p = Vector3::new(est.p.x, est.p.y, z.unwrap_or(est.p.z));
                        let v = if z.is_some() {
                            Vector3::new(v.x, v.y, 0.0)
                        } else {
                            v
                        };
                        (p, v, Vector3::zeros(), true)
                    }
                    _ => unreachable!("Off and Attitude are handled above"),
                };
                let e_p = p_sp - est.p;
                let e_v = v_sp - est.v;
                if !hold_xy {
                    self.integral += e_p * dt;
                }
                self.integral = self
                    .integral
                    .zip_map(&g.i_range, |i, lim| i.clamp(-lim, lim));
                let f = a_ff * g.mass
                    + Vector3::new(0.0, 0.0, g.mass * G)
                    + g.kp.component_mul(&e_p)
                    + g.kd.component_mul(&e_v)
                    + g.ki.component_mul(&self.integral);
                let thrust = f.dot(&z_body);
                let z_des = if f.norm() > 1e-9 {
                    f.normalize()
                } else {
                    Vector3::z()
                };
                let yaw = self.yaw_sp.to_radians();
                let x_c = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
                let y_des = z_des.cross(&x_c);
                let y_des = if y_des.norm() > 1e-9 {
                    y_des.normalize()
                } else {
                    Vector3::y()
                };
                let x_des = y_des.cross(&z_des);
                let r_des =
                    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_des, y_des, z_des]));
                (r_des, thrust)
            }
        };
        let rm = r.matrix();
        let rd = r_des.matrix();
        let e_r = vee(&(rd.transpose() * rm - rm.transpose() * rd));
        let w = est.rates_deg.map(f64::to_radians);
        let dw = (w - self.prev_rates) / dt;
        self.prev_rates = w;
        let mut m = -g.k_r.component_mul(&e_r) - g.k_w.component_mul(&w);
        m.x -= g.kd_omega_rp * dw.x;
        m.y -= g.kd_omega_rp * dw.y;
        self.moment = m.map(|v| v.clamp(-g.moment_limit, g.moment_limit));
        self.thrust = (thrust_n * g.mass_thrust).clamp(0.0, 65535.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::pid::tests::perfect;
    use crate::physics::quadrotor::{QuadParams, Quadrotor};

    fn fly(sp: impl Fn(f64) -> Setpoint, seconds: f64, start: Vector3<f64>) -> Quadrotor {
        let mut q = Quadrotor::new(QuadParams::default(), start);
        let mut c = MellingerController::new(MellingerGains::default());
        for tick in 0..(seconds * 1000.0) as u64 {
            let pwm = c.update(tick, &sp(tick as f64 / 1000.0), &perfect(&q));
            q.step(pwm, 0.0005);
            q.step(pwm, 0.0005);
        }
        q
    }

    #[test]
    fn holds_a_position_from_the_ground() {
        let target = Vector3::new(0.2, 0.1, 0.5);
        let q = fly(
            |_| Setpoint::Position {
                p: target,
                v: Vector3::zeros(),
                a: Vector3::zeros(),
                yaw_deg: 0.0,
            },
            8.0,
            Vector3::zeros(),
        );
        assert!((q.state().p - target).norm() < 0.03, "{:?}", q.state());
    }

    #[test]
    fn follows_a_moving_full_state_reference() {
        // A 0.3 m/s line along x at 1 m, starting on it: stays within a few cm.
        let q = fly(
            |t| Setpoint::Position {
                p: Vector3::new(0.3 * t, 0.0, 1.0),
                v: Vector3::new(0.3, 0.0, 0.0),
                a: Vector3::zeros(),
                yaw_deg: 0.0,
            },
            5.0,
            Vector3::new(0.0, 0.0, 1.0),
        );
        let s = q.state();
        assert!((s.p - Vector3::new(1.5, 0.0, 1.0)).norm() < 0.05, "{s:?}");
    }
}
