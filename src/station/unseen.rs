//! Where a drone the station no longer sees may be: its newest sample carried forward by what
//! the real firmware does with the last setpoint it was sent, and the region it may have
//! strayed into. Pure: a sample, what it was flying and an age in; a predicted state and a
//! [`Spread`] out.
//!
//! A Crazyflie whose link is lost (or whose samples stop) keeps flying its last setpoint; its
//! supervisor levels it out once that setpoint is `COMMANDER_WDT_TIMEOUT_STABILIZE` old
//! (500 ms) and stops its motors at `COMMANDER_WDT_TIMEOUT_SHUTDOWN` (2000 ms)
//! (crazyflie-firmware `src/modules/src/supervisor.c`, 2026.08). What it flies until then:
//! - a full-state setpoint: the position loop pulls it to the setpoint's position at its gain
//!   (`posCtlPid.xKp` 2.0), then, levelled out, it drifts at the speed it had left;
//! - a world velocity: it flies that velocity, and keeps it once levelled out;
//! - roll, pitch and thrust: it accelerates at the tilt it was given until the level-out
//!   settles, then keeps the speed gained, and the thrust it keeps lifts it once it is level;
//! - the high-level commander: the onboard planner holds it on its plan, and no setpoint
//!   watchdog applies; a landing ends on the floor when its plan does, a hover goes on.
//!
//! Around that the region grows by [`MODEL_ACCEL`] that no model of the onboard loop catches,
//! and by the velocity loop's lag ([`VELOCITY_LAG_S`]) on the gap between the speed it had and
//! the one it heads for. It may fall at any time (a flat battery, a reboot, the shutdown): the
//! region reaches down to the floor. Once the motors must be off and it must have hit the
//! floor, it lies there: the region, a little wider for the crash, stops growing, and reaches
//! up to the ceiling ([`CRASH_COLUMN`]): the others keep out of the airspace over a crash, so
//! that landing where they are never lands them on it.

use nalgebra::Vector3;

use crate::law::DroneState;
use crate::separation::Spread;

/// The firmware's level-out, s after the last setpoint (`COMMANDER_WDT_TIMEOUT_STABILIZE`).
pub const LEVEL_OUT_S: f64 = 0.5;
/// The firmware's motor shutdown, s after the last setpoint (`COMMANDER_WDT_TIMEOUT_SHUTDOWN`).
pub const SHUTDOWN_S: f64 = 2.0;
/// How long the attitude loop takes to level a tilted Crazyflie, s.
pub const SETTLE_S: f64 = 0.1;
/// The position loop's gain, 1/s (crazyflie-firmware `posCtlPid.xKp`, `yKp`, `zKp`).
pub const POSITION_GAIN: f64 = 2.0;
/// How long the velocity loop takes to close most of a speed gap, s.
pub const VELOCITY_LAG_S: f64 = 0.2;
/// Acceleration the prediction may miss besides its model, m/s^2: drag, the onboard loops'
/// own ways to their setpoints, a draught.
pub const MODEL_ACCEL: f64 = 0.3;
/// How much of a tilt's acceleration the prediction may miss: the thrust map's error and
/// the battery's sag.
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

/// What a drone was flying when the station last saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Flown {
    /// A full-state setpoint at this position, m.
    Position(Vector3<f64>),
    /// A world-frame velocity setpoint, m/s.
    Velocity(Vector3<f64>),
    /// A roll/pitch/thrust setpoint that carries this acceleration, m/s^2.
    Attitude(Vector3<f64>),
    /// The onboard high-level commander's landing, with this long left of its plan when
    /// the sample was taken, s: no setpoint watchdog; on the floor once the plan is over.
    Landing(f64),
    /// The onboard high-level commander's hover (or nothing): no setpoint watchdog.
    Held,
}

/// A drone last seen at `sample` (`age` s old), flying `flown`: its predicted state and where
/// around it it may be. Non-finite numbers give non-finite states (the filter skips such
/// objects, as it does any other); an age that is not a number counts as none.
pub fn whereabouts(sample: &DroneState, flown: Flown, age: f64) -> (DroneState, Spread) {
    let age = age.max(0.0);
    let (p0, v0) = (sample.p, sample.v);
    if let Flown::Held | Flown::Landing(_) = flown {
        let held = (0.5 * MODEL_ACCEL * age * age).min(HOLD_RADIUS);
        let r = held + v0.norm() * VELOCITY_LAG_S;
        let rate = if held < HOLD_RADIUS {
            growth(MODEL_ACCEL, age)
        } else {
            0.0
        };
        if let Flown::Landing(left) = flown
            && age >= left
        {
            let state = DroneState {
                p: Vector3::new(p0.x, p0.y, 0.0),
                v: Vector3::zeros(),
            };
            return (state, around(0.0, r, FLOOR_HEIGHT, 0.0));
        }
        let state = DroneState {
            p: Vector3::new(p0.x, p0.y, p0.z.max(0.0)),
            v: Vector3::zeros(),
        };
        return (state, around(p0.z, r, r, rate));
    }
    let (gap, tilt) = match flown {
        Flown::Position(p) => ((POSITION_GAIN * (p - p0) - v0).norm(), 0.0),
        Flown::Velocity(v) => ((v - v0).norm(), 0.0),
        Flown::Attitude(u) => (0.0, horizontal(&u).norm()),
        Flown::Held | Flown::Landing(_) => (0.0, 0.0),
    };
    let a = MODEL_ACCEL + TILT_ERROR * tilt;
    let base = gap * VELOCITY_LAG_S;
    let fall_from = centre(p0, v0, flown, SHUTDOWN_S).0.z.max(0.0);
    let ground = SHUTDOWN_S
        + (2.0 * (fall_from + base + radius(a, SHUTDOWN_S) + climb(tilt, SHUTDOWN_S)) / G).sqrt();
    if age >= ground {
        let (spot, _) = centre(p0, v0, flown, ground);
        let state = DroneState {
            p: Vector3::new(spot.x, spot.y, 0.0),
            v: Vector3::zeros(),
        };
        let spread = Spread {
            radius: base + radius(a, ground) + CRASH_SLIDE,
            below: 0.0,
            above: CRASH_COLUMN,
            growth: 0.0,
        };
        return (state, spread);
    }
    let (p, v) = centre(p0, v0, flown, age);
    let r = base + radius(a, age);
    let z = p.z.max(0.0);
    let state = DroneState {
        p: Vector3::new(p.x, p.y, z),
        v,
    };
    (state, around(z, r, r + climb(tilt, age), growth(a, age)))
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

/// A region `radius` wide and `above` high over a point `z` over the floor, down to it.
fn around(z: f64, radius: f64, above: f64, growth: f64) -> Spread {
    Spread {
        radius,
        below: z.max(0.0),
        above,
        growth,
    }
}

/// The middle of where a drone last seen at `p0`, `v0` flying `flown` is `age` s later, and
/// its velocity there (motors on).
fn centre(
    p0: Vector3<f64>,
    v0: Vector3<f64>,
    flown: Flown,
    age: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    match flown {
        Flown::Position(p) => {
            // Towards the setpoint at the loop's gain; levelled out, drifting horizontally
            // at the speed it had left (the height is still held).
            let at = |t: f64| p + (p0 - p) * (-POSITION_GAIN * t).exp();
            let t = age.min(LEVEL_OUT_S);
            let (mut c, mut v) = (at(t), (p - at(t)) * POSITION_GAIN);
            if age > LEVEL_OUT_S {
                v.z = 0.0;
                c += v * (age - LEVEL_OUT_S);
            }
            (c, v)
        }
        Flown::Velocity(v) => (p0 + v * age, v),
        Flown::Attitude(u) => {
            let u = horizontal(&u);
            let t1 = LEVEL_OUT_S + SETTLE_S;
            let t = age.min(t1);
            let v = v0 + u * t;
            (p0 + v0 * age + u * (0.5 * t * t + t * (age - t)), v)
        }
        Flown::Held | Flown::Landing(_) => (p0, Vector3::zeros()),
    }
}

fn horizontal(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, v.y, 0.0)
}

/// How far from the centre a drone whose acceleration the model misses by up to `a` may be
/// after `age` s: `a t^2 / 2` until the level-out settles, then at the speed gained.
fn radius(a: f64, age: f64) -> f64 {
    let t1 = LEVEL_OUT_S + SETTLE_S;
    let t = age.min(t1);
    0.5 * a * t * t + a * t1 * (age - t1).max(0.0)
}

/// The rate of [`radius`], m/s.
fn growth(a: f64, age: f64) -> f64 {
    a * age.min(LEVEL_OUT_S + SETTLE_S)
}

/// How much a drone levelled out from a tilt that carried `tilt` m/s^2 may have climbed
/// `age` s after its last setpoint: the thrust it keeps lifts it by g (1/cos - 1).
fn climb(tilt: f64, age: f64) -> f64 {
    let lift = G * ((1.0 + (tilt / G).powi(2)).sqrt() - 1.0);
    let t = (age - LEVEL_OUT_S).max(0.0);
    0.5 * lift * t * t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seen(x: f64, z: f64, vx: f64) -> DroneState {
        DroneState {
            p: Vector3::new(x, 0.0, z),
            v: Vector3::new(vx, 0.0, 0.0),
        }
    }

    #[test]
    fn a_velocity_setpoint_is_flown_on() {
        let v = Vector3::new(0.5, 0.0, 0.0);
        let (s, sp) = whereabouts(&seen(1.0, 1.0, 0.5), Flown::Velocity(v), 0.0);
        assert_eq!(s.p, Vector3::new(1.0, 0.0, 1.0));
        assert_eq!((sp.radius, sp.below), (0.0, 1.0));
        let (s, sp) = whereabouts(&seen(1.0, 1.0, 0.5), Flown::Velocity(v), 0.4);
        assert!((s.p.x - 1.2).abs() < 1e-12);
        assert!((sp.radius - 0.5 * MODEL_ACCEL * 0.16).abs() < 1e-12);
        assert!((sp.growth - MODEL_ACCEL * 0.4).abs() < 1e-12);
        // A speed gap widens it by the loop's lag.
        let (_, wide) = whereabouts(&seen(1.0, 1.0, 0.0), Flown::Velocity(v), 0.4);
        assert!((wide.radius - sp.radius - 0.5 * VELOCITY_LAG_S).abs() < 1e-12);
    }

    #[test]
    fn a_full_state_setpoint_pulls_it_to_its_position_then_it_drifts() {
        let to = Vector3::new(0.2, 0.0, 1.0);
        let f = Flown::Position(to);
        let (s, _) = whereabouts(&seen(0.0, 1.0, 0.4), f, LEVEL_OUT_S);
        let left = 0.2 * (-POSITION_GAIN * LEVEL_OUT_S).exp();
        assert!((s.p.x - (0.2 - left)).abs() < 1e-12);
        assert!((s.v.x - POSITION_GAIN * left).abs() < 1e-12);
        let (later, _) = whereabouts(&seen(0.0, 1.0, 0.4), f, 1.5);
        assert!((later.p.x - s.p.x - s.v.x).abs() < 1e-12);
        assert_eq!(later.p.z, 1.0);
    }

    #[test]
    fn a_tilt_accelerates_it_until_levelled_then_it_keeps_the_speed() {
        let u = Vector3::new(2.0, 0.0, 0.0);
        let f = Flown::Attitude(u);
        let t1 = LEVEL_OUT_S + SETTLE_S;
        let (s, sp) = whereabouts(&seen(0.0, 1.0, 0.0), f, t1);
        assert!((s.p.x - t1 * t1).abs() < 1e-12);
        assert!((s.v.x - 2.0 * t1).abs() < 1e-12);
        let a = TILT_ERROR * 2.0 + MODEL_ACCEL;
        assert!((sp.radius - 0.5 * a * t1 * t1).abs() < 1e-12);
        let (later, sp2) = whereabouts(&seen(0.0, 1.0, 0.0), f, 1.5);
        assert!((later.p.x - s.p.x - 2.0 * t1 * (1.5 - t1)).abs() < 1e-12);
        assert!((sp2.radius - sp.radius - a * t1 * (1.5 - t1)).abs() < 1e-12);
        assert!(
            sp2.above > sp2.radius,
            "the kept thrust lifts it once level"
        );
        // The growth is the radius' rate.
        let h = 1e-6;
        for t in [0.2, 0.9, 1.9] {
            let r = |t| whereabouts(&seen(0.0, 1.0, 0.0), f, t).1;
            let rate = (r(t + h).radius - r(t).radius) / h;
            assert!((rate - r(t).growth).abs() < 1e-4, "{t}: {rate}");
        }
    }

    #[test]
    fn after_the_shutdown_and_the_fall_it_lies_on_the_floor() {
        let f = Flown::Velocity(Vector3::new(1.0, 0.0, 0.0));
        let (before, sp) = whereabouts(&seen(0.0, 1.0, 1.0), f, SHUTDOWN_S);
        assert_eq!(before.p.z, 1.0);
        assert!(sp.growth > 0.0);
        let (s, sp) = whereabouts(&seen(0.0, 1.0, 1.0), f, 10.0);
        assert_eq!(s.p.z, 0.0);
        assert_eq!(s.v, Vector3::zeros());
        assert_eq!((sp.below, sp.above, sp.growth), (0.0, CRASH_COLUMN, 0.0));
        // It went no further than it could fly before it hit the floor.
        assert!(s.p.x > SHUTDOWN_S && s.p.x < SHUTDOWN_S + 0.6, "{}", s.p.x);
        assert_eq!(whereabouts(&seen(0.0, 1.0, 1.0), f, 60.0), (s, sp));
    }

    #[test]
    fn the_high_level_commander_holds_it_and_it_never_falls() {
        let (s, sp) = whereabouts(&seen(1.0, 1.0, 0.0), Flown::Held, 60.0);
        assert_eq!(s.p, Vector3::new(1.0, 0.0, 1.0));
        assert_eq!(sp.radius, HOLD_RADIUS);
        assert_eq!(sp.below, 1.0);
    }

    #[test]
    fn a_landing_ends_on_the_floor_when_its_plan_does() {
        let s = seen(1.0, 1.0, 0.0);
        let (up, sp) = whereabouts(&s, Flown::Landing(1.0), 0.5);
        assert_eq!((up.p.z, sp.below), (1.0, 1.0));
        let (down, sp) = whereabouts(&s, Flown::Landing(1.0), 1.0);
        assert_eq!(down.p, Vector3::new(1.0, 0.0, 0.0));
        assert_eq!((sp.above, sp.growth), (FLOOR_HEIGHT, 0.0));
        assert!(sp.radius <= HOLD_RADIUS);
    }

    #[test]
    fn either_guess_is_inside_the_region_of_both() {
        let f = Flown::Velocity(Vector3::new(1.0, 0.0, 0.0));
        let s = seen(0.0, 1.0, 1.0);
        let a = whereabouts(&s, f, 1.0);
        let b = whereabouts(&s, Flown::Held, 1.0);
        let (c, r) = either(a, b);
        for (g, gr) in [a, b] {
            let off = horizontal(&(g.p - c.p)).norm() + gr.radius;
            assert!(off <= r.radius + 1e-12);
            assert!(g.p.z - gr.below >= c.p.z - r.below - 1e-12);
            assert!(g.p.z + gr.above <= c.p.z + r.above + 1e-12);
        }
        assert!(r.growth >= a.1.growth.max(b.1.growth) + 0.5 - 1e-12);
    }

    #[test]
    fn bad_numbers_stay_bad_and_do_not_panic() {
        let nan = Vector3::repeat(f64::NAN);
        let bad = DroneState { p: nan, v: nan };
        for f in [
            Flown::Position(nan),
            Flown::Velocity(nan),
            Flown::Attitude(nan),
            Flown::Landing(f64::NAN),
            Flown::Held,
        ] {
            let (s, _) = whereabouts(&bad, f, 1.0);
            assert!(s.p.x.is_nan());
        }
        let f = Flown::Velocity(Vector3::new(0.5, 0.0, 0.0));
        let s = seen(0.0, 1.0, 0.5);
        assert_eq!(whereabouts(&s, f, f64::NAN), whereabouts(&s, f, 0.0));
    }
}
