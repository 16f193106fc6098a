//! Where a drone the station no longer sees may be: its newest sample carried forward by what
//! the real firmware does with the last setpoint it was sent, and the region it may have
//! strayed into. Pure: a sample, what it was flying and an age in; a predicted state and a
//! [`Spread`] out.
//!
//! A Crazyflie whose link is lost (or whose samples stop) keeps flying its last setpoint; its
//! supervisor levels it out once that setpoint is `COMMANDER_WDT_TIMEOUT_STABILIZE` old
//! (500 ms: roll and pitch 0, the vertical mode kept) and stops its motors at
//! `COMMANDER_WDT_TIMEOUT_SHUTDOWN` (2000 ms) (crazyflie-firmware `src/modules/src/supervisor.c`,
//! 2026.08); with the emergency-stop watchdog armed (`estop_keepalive`) it stops them 1 s after
//! the last keepalive (`DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT`), whatever it flies. Until then:
//! - a full-state setpoint: the Mellinger controller (full-state mode's) pulls it towards the
//!   point where its position and velocity errors balance the setpoint's feed-forward
//!   (`controller_mellinger.c`: kp_xy 0.4, kd_xy 0.2, kp_z 1.25, kd_z 0.4, mass 0.029 kg),
//!   from the velocity it had; levelled out, it drifts at the speed it had left, its height
//!   still held;
//! - a world velocity (the PID velocity loop): it closes on that velocity, and keeps it once
//!   levelled out;
//! - roll, pitch and thrust: it accelerates at the tilt and thrust it was given until the
//!   level-out settles, then keeps the speed gained, the thrust it keeps lifting it once level;
//! - the high-level commander: the onboard planner holds it on its plan, and no setpoint
//!   watchdog applies; a landing ends on the floor when its plan does, a hover goes on;
//! - a drone flown by someone else (a tracked-only obstacle): on at its velocity.
//!
//! Around that the region grows by what the model may miss ([`MODEL_ACCEL`] that no model of
//! the onboard loop catches, and a share, [`TILT_ERROR`], of the acceleration it was flying),
//! as the onboard loop it flies answers that miss (`missed`): a closed loop holds it, a tilt
//! does not. It may fall at any time (a flat battery, a reboot, the shutdown): the region
//! reaches down to the floor. Once the motors
//! must be off and it must have hit the floor, it lies there: the region, a little wider for the
//! crash, stops growing, and reaches up to the ceiling ([`CRASH_COLUMN`]): the others keep out
//! of the airspace over a crash, so that landing where they are never lands them on it.

use nalgebra::Vector3;

use crate::law::DroneState;
use crate::separation::Spread;

/// The firmware's level-out, s after the last setpoint (`COMMANDER_WDT_TIMEOUT_STABILIZE`).
pub const LEVEL_OUT_S: f64 = 0.5;
/// The firmware's motor shutdown, s after the last setpoint (`COMMANDER_WDT_TIMEOUT_SHUTDOWN`).
pub const SHUTDOWN_S: f64 = 2.0;
/// The emergency-stop watchdog's timeout, s after the last keepalive
/// (`DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT`).
pub const ESTOP_WATCHDOG_S: f64 = 1.0;
/// How long the attitude loop takes to level a tilted Crazyflie, s.
pub const SETTLE_S: f64 = 0.1;
/// The Mellinger controller's position gains, N/m, horizontal and vertical (`kp_xy`, `kp_z`).
pub const MELLINGER_KP: (f64, f64) = (0.4, 1.25);
/// Its velocity gains, N s/m (`kd_xy`, `kd_z`).
pub const MELLINGER_KD: (f64, f64) = (0.2, 0.4);
/// The mass it assumes, kg.
pub const MELLINGER_MASS: f64 = 0.029;
/// How long the PID velocity loop takes to close a speed gap by 1/e, s (its 25 degrees of
/// tilt per m/s, `pid_vx_kp`: about 4.3 m/s^2 per m/s).
pub const VELOCITY_LAG_S: f64 = 0.23;
/// The heaviest Crazyflie the Mellinger gains may be holding, kg: its force on a position
/// error acts on the real mass, not on the mass it assumes (the firmware's constant is
/// 0.0325 kg with the thrust-upgrade kit, 0.0393 kg on the brushless 2.1; markers and decks
/// add to a 2.1's 29 g).
pub const HEAVIEST_MASS: f64 = 0.04;
/// Acceleration the prediction may miss besides its model, m/s^2: drag, the onboard loops'
/// own ways to their setpoints, a draught.
pub const MODEL_ACCEL: f64 = 0.3;
/// How much of the acceleration it was flying the prediction may miss: the thrust map's error,
/// the battery's sag, the tilt limit.
pub const TILT_ERROR: f64 = 0.25;
/// How far a drone the high-level commander holds may stray from its plan, m (what its
/// estimator may drift without the station's view of it).
pub const HOLD_RADIUS: f64 = 0.3;
/// Standard gravity, m/s^2.
pub const G: f64 = 9.81;
/// How far a Crazyflie that fell may slide or tumble on the floor, m.
pub const CRASH_SLIDE: f64 = 0.1;
/// How high a Crazyflie that landed reaches, m (its frame, its guards).
pub const FLOOR_HEIGHT: f64 = 0.1;
/// How high the region of a Crazyflie that fell reaches, m: the whole room, so that nobody
/// flies over a crashed drone, and so nobody lands on it when the swarm lands where it is.
pub const CRASH_COLUMN: f64 = 100.0;
/// Below this height a sample is on the floor, m.
pub const ON_FLOOR_Z: f64 = 0.1;
/// The time step of the onboard loops' model, s.
const STEP_S: f64 = 0.001;

/// The firmware's Kalman process noise on vertical acceleration, m/s^2
/// (`kalman_core_params_defaults.h`: `procNoiseAcc_z` 1.0; 0.5 horizontally): the largest
/// axis of its position variance grows fastest once no position measurement comes in.
pub const KALMAN_ACCEL_NOISE: f64 = 1.0;
/// How often the Kalman filter adds its process noise, s (every estimator pass, 1 kHz:
/// `kalmanCoreAddProcessNoise` with the time since its last call).
pub const KALMAN_NOISE_DT: f64 = 0.001;
/// A position variance at or below this is a fix (a Lighthouse or motion-capture fix keeps
/// it near 1e-5), m^2.
pub const FIXED_VARIANCE: f64 = 1e-4;
/// The acceleration error an estimate on the IMU alone integrates, m/s^2 (a tilt error of one
/// degree is 0.17 m/s^2 of gravity).
pub const IMU_DRIFT: f64 = 0.3;
/// The most an estimate is taken to be off, m: beyond, the variance is not a lost fix's (a
/// Kalman filter just reset starts from a huge one).
pub const MAX_DRIFT: f64 = 1.0;

/// When the firmware stops a drone's motors without the station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cutoff {
    /// After the last setpoint, s.
    pub setpoints_s: f64,
    /// After the last packet, while the high-level commander flies it (None: never).
    pub planner_s: Option<f64>,
}

impl Cutoff {
    /// The firmware's, with the emergency-stop watchdog armed or not.
    pub fn of(estop_keepalive: bool) -> Cutoff {
        if estop_keepalive {
            Cutoff {
                setpoints_s: ESTOP_WATCHDOG_S,
                planner_s: Some(ESTOP_WATCHDOG_S),
            }
        } else {
            Cutoff {
                setpoints_s: SHUTDOWN_S,
                planner_s: None,
            }
        }
    }
}

/// What a drone was flying when the station last saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Flown {
    /// A full-state setpoint (the Mellinger controller): position m, velocity m/s,
    /// acceleration m/s^2.
    FullState {
        /// Position, m.
        p: Vector3<f64>,
        /// Velocity, m/s.
        v: Vector3<f64>,
        /// Acceleration, m/s^2.
        a: Vector3<f64>,
    },
    /// A world-frame velocity setpoint, m/s.
    Velocity(Vector3<f64>),
    /// A roll/pitch/thrust setpoint that carries this acceleration, m/s^2.
    Attitude(Vector3<f64>),
    /// The onboard high-level commander's landing: this long left of its plan when the sample
    /// was taken, s, down to this height, m.
    Landing {
        /// s.
        left_s: f64,
        /// m.
        floor_z: f64,
    },
    /// The onboard high-level commander's hover.
    Held,
    /// Someone else flies it (a tracked-only obstacle).
    Free,
}

/// A drone last seen at `sample` (`age` s old), flying `flown`, its motors cut as `cutoff`
/// says: its predicted state and where around it it may be. Non-finite numbers give
/// non-finite states (the filter skips such objects, as it does any other); an age that is
/// not a number counts as none.
pub fn whereabouts(
    sample: &DroneState,
    flown: Flown,
    age: f64,
    cutoff: Cutoff,
) -> (DroneState, Spread) {
    let age = age.max(0.0);
    let a = MODEL_ACCEL + TILT_ERROR * flying_accel(sample, flown);
    let held = matches!(flown, Flown::Held | Flown::Landing { .. });
    // A held drone's plan starts where it was: it overshoots that by its velocity's lag.
    let overshoot = if held {
        sample.v.norm() * VELOCITY_LAG_S
    } else {
        0.0
    };
    // How far it may be from the centre after t s, and how fast that grows.
    let spread_of = |t: f64| {
        if held {
            let (r, rate) = held_radius(t);
            (r + overshoot, rate)
        } else {
            missed(a, t, flown)
        }
    };
    let off = match flown {
        Flown::Held | Flown::Landing { .. } => cutoff.planner_s,
        Flown::Free => None,
        _ => Some(cutoff.setpoints_s),
    };
    if let Some(off) = off {
        let (at_off, _) = centre(sample, flown, off);
        let ground = off + (2.0 * (at_off.z.max(0.0) + spread_of(off).0) / G).sqrt();
        if age >= ground {
            let (spot, _) = centre(sample, flown, ground);
            let state = DroneState {
                p: Vector3::new(spot.x, spot.y, 0.0),
                v: Vector3::zeros(),
            };
            let spread = Spread {
                radius: spread_of(ground).0 + CRASH_SLIDE,
                below: 0.0,
                above: CRASH_COLUMN,
                growth: 0.0,
            };
            return (state, spread);
        }
    }
    if let Flown::Landing { left_s, floor_z } = flown
        && age >= left_s
    {
        let state = DroneState {
            p: Vector3::new(sample.p.x, sample.p.y, floor_z),
            v: Vector3::zeros(),
        };
        let spread = Spread {
            radius: spread_of(age).0,
            below: floor_z.max(0.0),
            above: FLOOR_HEIGHT,
            growth: 0.0,
        };
        return (state, spread);
    }
    let (p, v) = centre(sample, flown, age);
    let (r, growth) = spread_of(age);
    let z = p.z.max(0.0);
    let state = DroneState {
        p: Vector3::new(p.x, p.y, z),
        v,
    };
    let spread = Spread {
        radius: r,
        below: z,
        above: r,
        growth,
    };
    (state, spread)
}

/// How far off the estimate of a drone whose Kalman filter reports `variance` (m^2, its largest
/// axis) may be, m, and how fast that grows, m/s: none for a fix; else the drift of
/// [`IMU_DRIFT`] over the time since the fix was lost, read off the variance, which grows as
/// `q^2 dt t^3 / 3` without measurements; at most [`MAX_DRIFT`].
pub fn drift(variance: f64) -> (f64, f64) {
    if !(variance > FIXED_VARIANCE && variance.is_finite()) {
        return (0.0, 0.0);
    }
    let q = KALMAN_ACCEL_NOISE;
    let t = (3.0 * variance / (q * q * KALMAN_NOISE_DT)).cbrt();
    let off = 0.5 * IMU_DRIFT * t * t;
    if off >= MAX_DRIFT {
        (MAX_DRIFT, 0.0)
    } else {
        (off, IMU_DRIFT * t)
    }
}

/// `spread` widened by an estimate that may be `off` m off, growing at `rate` m/s.
pub fn widened(spread: Spread, (off, rate): (f64, f64)) -> Spread {
    if off <= 0.0 {
        return spread;
    }
    Spread {
        radius: spread.radius + off,
        below: spread.below.max(off),
        above: spread.above + off,
        growth: spread.growth + rate,
    }
}

/// A drone that is out (lost, locked) seen on the floor at `sample`: its region, a column
/// that nobody flies over. None when it is not on the floor.
pub fn fallen(sample: &DroneState) -> Option<Spread> {
    (sample.p.z < ON_FLOOR_Z).then_some(Spread {
        radius: 0.0,
        below: sample.p.z.max(0.0),
        above: CRASH_COLUMN,
        growth: 0.0,
    })
}

/// One region that holds both `a` and `b` (two guesses of where a drone is): around their
/// middle, as wide and as tall as both, growing as fast as either and as their middles part.
pub fn either(a: (DroneState, Spread), b: (DroneState, Spread)) -> (DroneState, Spread) {
    let ((sa, ra), (sb, rb)) = (a, b);
    let mid = (sa.p + sb.p) * 0.5;
    let apart = horizontal(&(sa.p - sb.p)).norm() * 0.5;
    let lo = (sa.p.z - ra.below).min(sb.p.z - rb.below);
    let hi = (sa.p.z + ra.above).max(sb.p.z + rb.above);
    let parting = horizontal(&(sa.v - sb.v)).norm() * 0.5;
    let state = DroneState {
        p: mid,
        v: (sa.v + sb.v) * 0.5,
    };
    let spread = Spread {
        radius: apart + ra.radius.max(rb.radius),
        below: (mid.z - lo).max(0.0),
        above: (hi - mid.z).max(0.0),
        growth: ra.growth.max(rb.growth) + parting,
    };
    (state, spread)
}

/// The acceleration a drone flying `flown` from `sample` starts with, m/s^2.
fn flying_accel(sample: &DroneState, flown: Flown) -> f64 {
    match flown {
        Flown::FullState { p, v, a } => {
            mellinger_accel(&(p - sample.p), &(v - sample.v), &a).norm()
        }
        Flown::Velocity(v) => (v - sample.v).norm() / VELOCITY_LAG_S,
        Flown::Attitude(u) => u.norm(),
        Flown::Landing { .. } | Flown::Held | Flown::Free => 0.0,
    }
}

/// The Mellinger controller's acceleration for position error `e_p`, velocity error `e_v`
/// and feed-forward `a`, m/s^2.
fn mellinger_accel(e_p: &Vector3<f64>, e_v: &Vector3<f64>, a: &Vector3<f64>) -> Vector3<f64> {
    let (kp, kd) = (MELLINGER_KP, MELLINGER_KD);
    let m = MELLINGER_MASS;
    let k = |axis: usize| {
        if axis == 2 {
            (kp.1, kd.1)
        } else {
            (kp.0, kd.0)
        }
    };
    Vector3::from_fn(|i, _| {
        let (p, d) = k(i);
        a[i] + (p * e_p[i] + d * e_v[i]) / m
    })
}

/// The middle of where a drone last seen at `sample` flying `flown` is `age` s later, and its
/// velocity there (motors on).
fn centre(sample: &DroneState, flown: Flown, age: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (p0, v0) = (sample.p, sample.v);
    match flown {
        Flown::FullState { p, v, a } => {
            // The controller's loop, step by step, until the level-out; then the horizontal
            // drift, the height held where the loop had it.
            let t = age.min(LEVEL_OUT_S);
            let steps = (t / STEP_S).ceil().min(1e4) as usize;
            let h = if steps > 0 { t / steps as f64 } else { 0.0 };
            let (mut x, mut w) = (p0, v0);
            for _ in 0..steps {
                let acc = mellinger_accel(&(p - x), &(v - w), &a);
                w += acc * h;
                x += w * h;
            }
            if age > LEVEL_OUT_S {
                w.z = 0.0;
                x += w * (age - LEVEL_OUT_S);
            }
            (x, w)
        }
        Flown::Velocity(v) => {
            let fade = 1.0 - (-age / VELOCITY_LAG_S).exp();
            let p = p0 + v * age + (v0 - v) * (VELOCITY_LAG_S * fade);
            (p, v + (v0 - v) * (1.0 - fade))
        }
        Flown::Attitude(u) => {
            let uh = horizontal(&u);
            let t1 = LEVEL_OUT_S + SETTLE_S;
            let t = age.min(t1);
            let mut p = p0 + v0 * age + uh * (0.5 * t * t + t * (age - t));
            let mut v = v0 + uh * t;
            // Vertically: its own acceleration until the level-out, then the kept thrust's lift
            // once level.
            let tv = age.min(LEVEL_OUT_S);
            let after = (age - LEVEL_OUT_S).max(0.0);
            let lift = ((uh.norm_squared() + (G + u.z).powi(2)).sqrt() - G).max(0.0);
            p.z += u.z * (0.5 * tv * tv + tv * after) + 0.5 * lift * after * after;
            v.z += u.z * tv + lift * after;
            (p, v)
        }
        Flown::Free => (p0 + v0 * age, v0),
        Flown::Landing { .. } | Flown::Held => (p0, Vector3::zeros()),
    }
}

fn horizontal(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, v.y, 0.0)
}

/// How far from the centre a drone flying `flown`, whose acceleration the model misses by up
/// to `a`, may be after `age` s, and how fast that grows, m and m/s: what the onboard loop
/// does with that miss until the level-out settles, then on at the speed gained, while
/// [`MODEL_ACCEL`] (a level that is not quite level: nothing holds it horizontally any more)
/// acts unopposed.
/// - Roll, pitch and thrust: nothing closes on it, `a t^2 / 2`.
/// - A world velocity: the PID velocity loop closes on its setpoint's speed, so the miss
///   becomes a speed error of at most `a` times its lag.
/// - A full-state setpoint: the Mellinger loop holds it on the setpoint's position and
///   velocity until the level-out, so the miss is a displacement against its gains (the
///   horizontal, weaker ones, on the [`HEAVIEST_MASS`]).
fn missed(a: f64, age: f64, flown: Flown) -> (f64, f64) {
    let age = age.max(0.0);
    // The loop holds until the level-out; roll and pitch then settle to level.
    let t1 = match flown {
        Flown::FullState { .. } => LEVEL_OUT_S,
        _ => LEVEL_OUT_S + SETTLE_S,
    };
    let t = age.min(t1);
    let (x, v) = match flown {
        Flown::FullState { .. } => {
            let m = HEAVIEST_MASS;
            let (kp, kd) = (MELLINGER_KP.0 / m, MELLINGER_KD.0 / m);
            let steps = (t / STEP_S).ceil() as usize;
            let h = if steps > 0 { t / steps as f64 } else { 0.0 };
            let (mut x, mut v) = (0.0_f64, 0.0_f64);
            let mut far = 0.0_f64;
            for _ in 0..steps {
                v += (a - kp * x - kd * v) * h;
                x += v * h;
                far = far.max(x.abs());
            }
            (far, v.abs())
        }
        Flown::Velocity(_) => {
            let tau = VELOCITY_LAG_S;
            let fade = 1.0 - (-t / tau).exp();
            (a * tau * (t - tau * fade), a * tau * fade)
        }
        _ => (0.5 * a * t * t, a * t),
    };
    let after = (age - t1).max(0.0);
    let trim = MODEL_ACCEL.min(a);
    (x + v * after + 0.5 * trim * after * after, v + trim * after)
}

/// The radius of a drone the high-level commander holds, and its rate: what the model misses,
/// up to [`HOLD_RADIUS`].
fn held_radius(age: f64) -> (f64, f64) {
    let r = 0.5 * MODEL_ACCEL * age * age;
    if r < HOLD_RADIUS {
        (r, MODEL_ACCEL * age)
    } else {
        (HOLD_RADIUS, 0.0)
    }
}

#[cfg(test)]
mod tests;
