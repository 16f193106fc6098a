//! A 6-DOF model of a Crazyflie 2.1: rigid body, four motors with first-order lag, thrust and
//! yaw torque per motor, rotor drag, ground contact. Motor commands are PWM values (0..65535)
//! as the firmware's mixer writes them. Pure: [`Quadrotor::step`] takes `dt`.
//!
//! Motor layout (x forward, y left, z up): M1 front right, M2 back right, M3 back left,
//! M4 front left, at `arm` metres on the diagonals; M1 and M3 turn clockwise (their reaction
//! torque is +z), M2 and M4 counter-clockwise.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::{BodyState, G};

/// Thrust of one motor as a function of its PWM command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ThrustCurve {
    /// F = a pwm^2 + b pwm + c (Förster's identification of the Crazyflie 2.0).
    Quadratic {
        /// N per pwm^2.
        a: f64,
        /// N per pwm.
        b: f64,
        /// N.
        c: f64,
    },
    /// F = pwm / 65535 * max (the current firmware's battery-compensated, linearised map).
    Linear {
        /// Thrust at full command, N.
        max: f64,
    },
}

impl ThrustCurve {
    /// Förster's curve: 0.16 N at full command, 27 g hover near pwm 36 000.
    pub const FORSTER: ThrustCurve = ThrustCurve::Quadratic {
        a: 2.130295e-11,
        b: 1.032633e-6,
        c: 5.484560e-4,
    };

    /// Thrust in newtons for `pwm` (0 below 1: motors stopped).
    pub fn thrust(&self, pwm: f64) -> f64 {
        if pwm < 1.0 {
            return 0.0;
        }
        match *self {
            ThrustCurve::Quadratic { a, b, c } => a * pwm * pwm + b * pwm + c,
            ThrustCurve::Linear { max } => pwm / 65535.0 * max,
        }
    }
}

/// Physical parameters (Crazyflie 2.1 defaults; every one may be changed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadParams {
    /// Mass, kg.
    pub mass: f64,
    /// Motor to centre, m.
    pub arm: f64,
    /// Principal moments of inertia, kg m^2.
    pub inertia: Vector3<f64>,
    /// PWM to thrust.
    pub thrust: ThrustCurve,
    /// Yaw torque per newton of thrust, m.
    pub yaw_torque_per_newton: f64,
    /// Motor time constant, s (first-order lag on thrust).
    pub motor_tau: f64,
    /// Förster's rotor drag: force = drag (component-wise) * body velocity * sum of rotor speeds.
    pub drag: Vector3<f64>,
    /// Thrust per rotor speed squared, N / (rad/s)^2 (to get rotor speeds for the drag).
    pub k_thrust: f64,
}

impl Default for QuadParams {
    fn default() -> Self {
        QuadParams {
            mass: 0.029,
            arm: 0.046,
            inertia: Vector3::new(16.57e-6, 16.66e-6, 29.26e-6),
            thrust: ThrustCurve::FORSTER,
            yaw_torque_per_newton: 0.005964552,
            motor_tau: 0.06,
            drag: Vector3::new(-9.1785e-7, -9.1785e-7, -10.311e-7),
            // Hover (0.071 N per motor) at about 1650 rad/s.
            k_thrust: 2.6e-8,
        }
    }
}

/// The quadrotor: its body and its motors' present thrusts.
#[derive(Debug, Clone, PartialEq)]
pub struct Quadrotor {
    /// Parameters.
    pub params: QuadParams,
    body: BodyState,
    motor: [f64; 4],
    /// (dt, 1 - exp(-dt / tau)) of the last step: the lag's blend, computed once per dt.
    blend: (f64, f64),
}

impl Quadrotor {
    /// Standing on the ground at `p`, motors stopped.
    pub fn new(params: QuadParams, p: Vector3<f64>) -> Self {
        Quadrotor {
            params,
            body: BodyState::at_rest(p),
            motor: [0.0; 4],
            blend: (0.0, 0.0),
        }
    }

    /// The true state.
    pub fn state(&self) -> &BodyState {
        &self.body
    }

    /// The thrust of each motor now, N.
    pub fn motor_thrusts(&self) -> [f64; 4] {
        self.motor
    }

    /// True when resting on the ground.
    pub fn on_ground(&self) -> bool {
        self.body.p.z <= 0.0 && self.body.v.z.abs() < 1e-9
    }

    /// Advances by `dt` seconds with motor commands `pwm` held constant.
    pub fn step(&mut self, pwm: [u16; 4], dt: f64) {
        if self.blend.0 != dt {
            self.blend = (dt, 1.0 - (-dt / self.params.motor_tau).exp());
        }
        let par = &self.params;
        // Exact first-order lag over dt.
        let blend = self.blend.1;
        for (f, &cmd) in self.motor.iter_mut().zip(&pwm) {
            let target = par.thrust.thrust(cmd as f64);
            *f += (target - *f) * blend;
        }
        let [f1, f2, f3, f4] = self.motor;
        let d = par.arm * std::f64::consts::FRAC_1_SQRT_2;
        let torque = Vector3::new(
            d * (-f1 - f2 + f3 + f4),
            d * (-f1 + f2 + f3 - f4),
            par.yaw_torque_per_newton * (f1 - f2 + f3 - f4),
        );
        let total = f1 + f2 + f3 + f4;
        let rotor_speed: f64 = self.motor.iter().map(|f| (f / par.k_thrust).sqrt()).sum();

        let b = &mut self.body;
        let r = b.q.to_rotation_matrix();
        let v_body = r.inverse_transform_vector(&b.v);
        let drag_body = par.drag.component_mul(&v_body) * rotor_speed;
        let force = r * (Vector3::new(0.0, 0.0, total) + drag_body);
        let a = force / par.mass - Vector3::new(0.0, 0.0, G);

        // Semi-implicit Euler: velocities first, then positions with the new velocities.
        b.v += a * dt;
        b.p += b.v * dt;
        b.a = a;
        let jw = par.inertia.component_mul(&b.w);
        let dw = (torque - b.w.cross(&jw)).component_div(&par.inertia);
        b.w += dw * dt;
        // First-order exponential map, renormalised once.
        let half = b.w * (0.5 * dt);
        let dq = Quaternion::new(1.0, half.x, half.y, half.z);
        b.q = UnitQuaternion::new_normalize(b.q.into_inner() * dq);

        // The ground: no sinking, no sliding, no tipping while pressed onto it.
        if b.p.z <= 0.0 {
            b.p.z = 0.0;
            if b.v.z <= 0.0 {
                b.v = Vector3::zeros();
                b.a = Vector3::zeros();
                b.w = Vector3::zeros();
                let (_, _, yaw) = b.q.euler_angles();
                b.q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_thrust_near_36000_for_27_grams() {
        let f = ThrustCurve::FORSTER.thrust(36000.0) * 4.0;
        assert!((f / G - 0.0266).abs() < 0.001, "{} kg", f / G);
        assert!((ThrustCurve::FORSTER.thrust(65535.0) - 0.16).abs() < 0.001);
        assert_eq!(ThrustCurve::Linear { max: 0.12 }.thrust(65535.0), 0.12);
        assert_eq!(ThrustCurve::FORSTER.thrust(0.0), 0.0);
    }

    #[test]
    fn stays_on_the_ground_without_thrust_and_falls_from_the_air() {
        let mut q = Quadrotor::new(QuadParams::default(), Vector3::zeros());
        for _ in 0..1000 {
            q.step([0; 4], 0.001);
        }
        assert_eq!(q.state().p, Vector3::zeros());
        let mut q = Quadrotor::new(QuadParams::default(), Vector3::new(0.0, 0.0, 1.0));
        for _ in 0..100 {
            q.step([0; 4], 0.001);
        }
        // 0.1 s of free fall: about 4.9 cm.
        assert!((q.state().p.z - (1.0 - 0.5 * G * 0.01)).abs() < 2e-3);
    }

    #[test]
    fn full_throttle_climbs_and_differential_thrust_rolls() {
        let mut q = Quadrotor::new(QuadParams::default(), Vector3::zeros());
        for _ in 0..500 {
            q.step([60000; 4], 0.001);
        }
        assert!(q.state().p.z > 0.1, "{:?}", q.state().p);
        assert!(
            q.state().w.norm() < 1e-9,
            "symmetric thrust does not rotate"
        );
        // Left motors (M3, M4) harder: positive roll about +x.
        let mut q = Quadrotor::new(QuadParams::default(), Vector3::new(0.0, 0.0, 1.0));
        q.step([30000, 30000, 40000, 40000], 0.01);
        assert!(q.state().w.x > 0.0);
        // M1 and M3 harder: yaw counter-clockwise (+z).
        let mut q = Quadrotor::new(QuadParams::default(), Vector3::new(0.0, 0.0, 1.0));
        q.step([40000, 30000, 40000, 30000], 0.01);
        assert!(q.state().w.z > 0.0);
        // Back motors (M2, M3) harder: nose down, positive rotation about +y.
        let mut q = Quadrotor::new(QuadParams::default(), Vector3::new(0.0, 0.0, 1.0));
        q.step([30000, 40000, 40000, 30000], 0.01);
        assert!(q.state().w.y > 0.0);
    }
}
