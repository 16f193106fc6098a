//! One virtual Crazyflie: the emulated firmware, an airframe (physics with its onboard
//! controller) and the positioning system's view of it (noise and delay), advanced one
//! 1 kHz firmware tick at a time. Pure and seeded: the same packets at the same ticks give
//! the same flight.

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;

use crate::control::mellinger::{MellingerController, MellingerGains};
use crate::control::pid::{PidController, PidGains};
use crate::control::{Estimate, Setpoint, Vertical};
use crate::crtp::Packet;
use crate::firmware::system::{Control, Firmware, FirmwareConfig, Sensed};
use crate::physics::quadrotor::{QuadParams, Quadrotor};
use crate::physics::{BodyState, G};

/// Which physics the vehicle flies with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Model {
    /// 6-DOF quadrotor with the onboard PID or Mellinger controller.
    Quadrotor,
    /// The paper's double integrator: setpoints are executed exactly.
    PointMass,
}

/// How the vehicle is built.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleConfig {
    /// Physics model.
    pub model: Model,
    /// Where it stands at boot, m.
    pub start: Vector3<f64>,
    /// Firmware facts (radio address, battery).
    pub firmware: FirmwareConfig,
    /// Quadrotor parameters.
    pub quad: QuadParams,
    /// Position noise of the estimate, m (standard deviation).
    pub position_noise: f64,
    /// Velocity noise of the estimate, m/s.
    pub velocity_noise: f64,
    /// Delay of the estimate, ms.
    pub delay_ms: usize,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            model: Model::Quadrotor,
            start: Vector3::zeros(),
            firmware: FirmwareConfig::default(),
            quad: QuadParams::default(),
            position_noise: 0.001,
            velocity_noise: 0.005,
            delay_ms: 0,
            seed: 0,
        }
    }
}

#[derive(Debug, Clone)]
enum Airframe {
    Quad {
        body: Box<Quadrotor>,
        pid: Box<PidController>,
        mellinger: Box<MellingerController>,
    },
    PointMass {
        body: BodyState,
        last: Option<Setpoint>,
    },
}

/// A virtual Crazyflie.
#[derive(Debug, Clone)]
pub struct Vehicle {
    fw: Firmware,
    air: Airframe,
    rng: Pcg64,
    pos_noise: Option<Normal<f64>>,
    vel_noise: Option<Normal<f64>>,
    history: VecDeque<BodyState>,
    delay: usize,
    tick: u64,
    pwm: [u16; 4],
    mass: f64,
    rpy_deg: Vector3<f64>,
    fix: Fix,
}

/// The positioning system's hold on the estimate: a lost fix (a Lighthouse or Loco system
/// that no longer sees the drone) leaves the Kalman filter on the IMU alone, so a small
/// acceleration error (a tilt estimated a degree off reads as 0.17 m/s^2) integrates into a
/// drift of the estimate; once the fix is back, the filter pulls the estimate back within a
/// few of its updates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Fix {
    /// Ms of firmware ticks the fix is still lost for.
    lost_ms: u64,
    /// Ms since the fix was lost (0 with a fix).
    unfixed_ms: u64,
    /// The acceleration error integrated while it is lost, m/s^2.
    bias: Vector3<f64>,
    /// The estimate's position and velocity errors, m and m/s.
    dp: Vector3<f64>,
    dv: Vector3<f64>,
}

/// How large the acceleration error of an estimate without a fix is, m/s^2 horizontally
/// (about a degree of tilt error) and vertically.
pub const DRIFT_ACCEL: (f64, f64) = (0.15, 0.05);

/// How fast the estimate comes back once the fix is back, s (time constant).
pub const REFIX_S: f64 = 0.1;

/// How much of the difference between an external position (motion capture forwarded by
/// the ground station, `send_extpos`/`send_extpose`) and the estimate one measurement takes
/// away: about the Kalman filter's gain for a measurement of `locSrv.extPosStdDev` = 1 cm
/// (variance 1e-4 m^2) against an estimate with a fix (about 1e-5 m^2): 0.1. At 100 Hz the
/// estimate follows the external positions within about a tenth of a second, and a drift
/// without the onboard fix stays at a few mm.
pub const EXTERNAL_GAIN: f64 = 0.1;

impl Fix {
    /// An external position fused: the estimate's error moves `EXTERNAL_GAIN` of the way to
    /// `error` (the measurement's own error: where it says the drone is, less where it
    /// is), its velocity error shrinks alike; a measured estimate has a fix.
    fn fuse(&mut self, error: Vector3<f64>) {
        self.dp += (error - self.dp) * EXTERNAL_GAIN;
        self.dv *= 1.0 - EXTERNAL_GAIN;
        self.unfixed_ms = 0;
    }

    /// One ms.
    fn step(&mut self) {
        const DT: f64 = 0.001;
        if self.lost_ms > 0 {
            self.lost_ms -= 1;
            self.unfixed_ms += 1;
            self.dv += self.bias * DT;
            self.dp += self.dv * DT;
        } else if self.unfixed_ms > 0 || self.dp != Vector3::zeros() || self.dv != Vector3::zeros()
        {
            self.unfixed_ms = 0;
            let keep = (-DT / REFIX_S).exp();
            self.dp *= keep;
            self.dv *= keep;
        }
    }
}

fn rpy_deg(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (r, p, y) = q.euler_angles();
    Vector3::new(r, p, y).map(f64::to_degrees)
}

impl Vehicle {
    /// Boots a vehicle standing at `cfg.start`.
    pub fn new(cfg: VehicleConfig) -> Self {
        let air = match cfg.model {
            Model::Quadrotor => Airframe::Quad {
                body: Box::new(Quadrotor::new(cfg.quad, cfg.start)),
                pid: Box::new(PidController::new(PidGains::default())),
                mellinger: Box::new(MellingerController::new(MellingerGains {
                    mass: cfg.quad.mass,
                    ..MellingerGains::default()
                })),
            },
            Model::PointMass => Airframe::PointMass {
                body: BodyState::at_rest(cfg.start),
                last: None,
            },
        };
        let normal = |s: f64| (s > 0.0).then(|| Normal::new(0.0, s).expect("positive sigma"));
        Vehicle {
            fw: Firmware::new(cfg.firmware.clone()),
            air,
            rng: Pcg64::seed_from_u64(cfg.seed),
            pos_noise: normal(cfg.position_noise),
            vel_noise: normal(cfg.velocity_noise),
            history: VecDeque::with_capacity(cfg.delay_ms + 1),
            delay: cfg.delay_ms,
            tick: 0,
            pwm: [0; 4],
            mass: cfg.quad.mass,
            rpy_deg: Vector3::zeros(),
            fix: Fix::default(),
        }
    }

    /// The true state of the body.
    pub fn body(&self) -> &BodyState {
        match &self.air {
            Airframe::Quad { body, .. } => body.state(),
            Airframe::PointMass { body, .. } => body,
        }
    }

    /// Whether any motor turns.
    pub fn motors_on(&self) -> bool {
        self.pwm.iter().any(|&m| m > 0)
    }

    /// The firmware.
    pub fn firmware(&self) -> &Firmware {
        &self.fw
    }

    /// The firmware, to configure it or inject a fault.
    pub fn firmware_mut(&mut self) -> &mut Firmware {
        &mut self.fw
    }

    /// The positioning system loses the drone for `d_s` seconds (see [`Fix`]); the direction
    /// of its estimate's drift is drawn from the vehicle's seeded noise.
    pub fn lose_fix(&mut self, d_s: f64) {
        let unit = rand_distr::Uniform::new(0.0, 1.0).expect("a range");
        let a = std::f64::consts::TAU * unit.sample(&mut self.rng);
        let up = if unit.sample(&mut self.rng) < 0.5 {
            -1.0
        } else {
            1.0
        };
        let (xy, z) = DRIFT_ACCEL;
        self.fix.bias = Vector3::new(xy * a.cos(), xy * a.sin(), z * up);
        self.fix.lost_ms = (d_s.max(0.0) * 1000.0).round() as u64;
    }

    /// Milliseconds since boot.
    pub fn now_ms(&self) -> u64 {
        self.tick
    }

    /// A packet from the ground arrives now.
    pub fn receive(&mut self, pkt: &Packet) {
        self.fw.handle(pkt);
    }

    /// A broadcast packet from the ground arrives now.
    pub fn receive_broadcast(&mut self, pkt: &Packet) {
        self.fw.handle_broadcast(pkt);
    }

    /// The radio link is up this tick (see [`Firmware::link_alive`]).
    pub fn link_alive(&mut self) {
        self.fw.link_alive();
    }

    /// Packets for the ground.
    pub fn drain(&mut self, out: &mut Vec<Packet>) {
        self.fw.drain(out);
    }

    /// The packet the next acknowledgement carries down, if any is queued.
    pub fn pop_tx(&mut self) -> Option<Packet> {
        self.fw.pop_tx()
    }

    fn sense(&mut self) -> Sensed {
        let truth = *self.body();
        let seen = if self.delay == 0 {
            truth
        } else {
            self.history.push_back(truth);
            while self.history.len() > self.delay + 1 {
                self.history.pop_front();
            }
            self.history.front().copied().unwrap_or(truth)
        };
        let mut noise = |d: &Option<Normal<f64>>| match d {
            Some(d) => Vector3::new(
                d.sample(&mut self.rng),
                d.sample(&mut self.rng),
                d.sample(&mut self.rng),
            ),
            None => Vector3::zeros(),
        };
        self.fix.step();
        if let Some(m) = self.fw.take_external() {
            self.fix.fuse(m - seen.p);
        }
        let p = seen.p + noise(&self.pos_noise.clone()) + self.fix.dp;
        let v = seen.v + noise(&self.vel_noise.clone()) + self.fix.dv;
        // Euler angles at 500 Hz, the attitude loops' rate (odd ticks reuse the last ones).
        if self.tick.is_multiple_of(2) || self.tick == 1 {
            self.rpy_deg = rpy_deg(&seen.q);
        }
        let rpy_deg = self.rpy_deg;
        // The accelerometer reads specific force: acceleration plus gravity, in body axes.
        let acc_body = truth
            .q
            .inverse_transform_vector(&(truth.a + Vector3::new(0.0, 0.0, G)))
            / G;
        Sensed {
            estimate: Estimate {
                p,
                v,
                rpy_deg,
                rates_deg: seen.w.map(f64::to_degrees),
            },
            accel: seen.a,
            attitude: seen.q,
            acc_body_g: acc_body,
            unfixed_s: self.fix.unfixed_ms as f64 / 1000.0,
        }
    }

    /// One firmware tick (1 ms).
    pub fn step(&mut self) {
        self.tick += 1;
        let sensed = self.sense();
        let Control {
            setpoint,
            controller,
        } = self.fw.tick(&sensed);
        let tick = self.tick;
        let mass = self.mass;
        self.pwm = match &mut self.air {
            Airframe::Quad {
                body,
                pid,
                mellinger,
            } => {
                let pwm = if controller == 2 {
                    mellinger.update(tick, &setpoint, &sensed.estimate)
                } else {
                    pid.update(tick, &setpoint, &sensed.estimate)
                };
                body.step(pwm, 0.0005);
                body.step(pwm, 0.0005);
                pwm
            }
            Airframe::PointMass { body, last } => {
                let fresh = *last != Some(setpoint);
                *last = Some(setpoint);
                point_mass_step(body, &setpoint, fresh, mass, 0.001)
            }
        };
        self.fw.set_motors(self.pwm);
    }
}

/// The firmware's velocity loop seen from outside, 1/s: the acceleration per m/s of velocity
/// error (its PID's 25 degrees of tilt per m/s of error, g * 25 pi / 180 = 4.3 m/s^2 per m/s
/// for small errors; the ground station's velocity mode counts on 4). Not modelled: its
/// 20-degree tilt limit (about 3.6 m/s^2 a horizontal axis) and the attitude lag; the
/// quadrotor model has both.
pub const VELOCITY_LOOP_GAIN: f64 = 4.0;

/// The point mass executes the setpoint: a new position setpoint puts it exactly at its
/// position and velocity, and it then moves under the setpoint's acceleration until the next;
/// velocities through the velocity loop ([`VELOCITY_LOOP_GAIN`]), a height exactly; attitude and thrust through the paper's model; motors off as a fall.
/// Returns nominal motor commands (36 000 each while it flies) so that the firmware sees it
/// flying.
fn point_mass_step(b: &mut BodyState, sp: &Setpoint, fresh: bool, mass: f64, dt: f64) -> [u16; 4] {
    let hover = [36000u16; 4];
    let gravity = Vector3::new(0.0, 0.0, -G);
    let (a, pwm) = match *sp {
        Setpoint::Off => {
            if b.p.z <= 0.0 {
                b.v = Vector3::zeros();
                b.a = Vector3::zeros();
                return [0; 4];
            }
            (gravity, [0; 4])
        }
        Setpoint::Position { p, v, a, yaw_deg } => {
            if fresh {
                b.p = p;
                b.v = v;
                b.q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians());
            }
            b.p += b.v * dt + a * (0.5 * dt * dt);
            b.v += a * dt;
            b.a = a;
            return hover;
        }
        Setpoint::Velocity {
            v,
            body,
            yaw_rate,
            z,
        } => {
            let (_, _, yaw) = b.q.euler_angles();
            let v = if body {
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw) * v
            } else {
                v
            };
            // The firmware's velocity loop, as a first-order lag: without it a velocity
            // setpoint of v + u / gain would be an acceleration of u / (gain dt).
            let a = (v - b.v) * VELOCITY_LOOP_GAIN;
            b.p += b.v * dt + a * (0.5 * dt * dt);
            b.v += a * dt;
            b.a = a;
            if let Some(z) = z {
                (b.p.z, b.v.z, b.a.z) = (z, 0.0, 0.0);
            }
            b.q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw + yaw_rate.to_radians() * dt);
            return hover;
        }
        Setpoint::Attitude {
            roll,
            pitch,
            yaw_rate,
            vertical,
        } => {
            let (_, _, yaw) = b.q.euler_angles();
            let yaw = yaw + yaw_rate.to_radians() * dt;
            let q = UnitQuaternion::from_euler_angles(roll.to_radians(), pitch.to_radians(), yaw);
            b.q = q;
            let z_axis = q * Vector3::z();
            let thrust_acc = match vertical {
                Vertical::Thrust(pwm) => {
                    4.0 * crate::physics::quadrotor::ThrustCurve::FORSTER.thrust(pwm) / mass
                }
                Vertical::Height(z) => {
                    b.p.z = z;
                    b.v.z = 0.0;
                    G / z_axis.z.max(0.1)
                }
                Vertical::Rate(vz) => {
                    b.v.z = vz;
                    G / z_axis.z.max(0.1)
                }
            };
            let mut a = z_axis * thrust_acc + gravity;
            if matches!(vertical, Vertical::Height(_) | Vertical::Rate(_)) {
                a.z = 0.0;
            }
            let pwm = match vertical {
                Vertical::Thrust(t) if t < 1.0 => [0; 4],
                _ => hover,
            };
            (a, pwm)
        }
    };
    b.v += a * dt;
    b.p += b.v * dt;
    b.a = a;
    if b.p.z <= 0.0 {
        b.p.z = 0.0;
        if b.v.z < 0.0 {
            b.v = Vector3::zeros();
            b.a = Vector3::zeros();
        }
    }
    pwm
}

#[cfg(test)]
mod tests;
