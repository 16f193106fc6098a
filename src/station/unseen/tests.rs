use super::*;

const QUIET: Cutoff = Cutoff {
    setpoints_s: SHUTDOWN_S,
    planner_s: None,
};

fn seen(x: f64, z: f64, vx: f64) -> DroneState {
    DroneState {
        p: Vector3::new(x, 0.0, z),
        v: Vector3::new(vx, 0.0, 0.0),
    }
}

fn at(s: &DroneState, f: Flown, t: f64) -> (DroneState, Spread) {
    whereabouts(s, f, t, QUIET)
}

#[test]
fn a_velocity_setpoint_is_closed_on_and_flown_on() {
    let v = Vector3::new(0.5, 0.0, 0.0);
    let (s, sp) = at(&seen(1.0, 1.0, 0.5), Flown::Velocity(v), 0.0);
    assert_eq!(s.p, Vector3::new(1.0, 0.0, 1.0));
    assert_eq!((sp.radius, sp.below), (0.0, 1.0));
    let (s, sp) = at(&seen(1.0, 1.0, 0.5), Flown::Velocity(v), 0.4);
    assert!((s.p.x - 1.2).abs() < 1e-12);
    // The velocity loop closes on what the model misses: a speed error of a * lag at most.
    let (tau, a) = (VELOCITY_LAG_S, MODEL_ACCEL);
    let fade = 1.0 - (-0.4 / tau).exp();
    assert!((sp.radius - a * tau * (0.4 - tau * fade)).abs() < 1e-12);
    assert!((sp.growth - a * tau * fade).abs() < 1e-12);
    assert!(sp.radius < 0.5 * a * 0.16, "less than unopposed");
    // From rest it lags behind the setpoint's path, and its region is wider.
    let (lag, wide) = at(&seen(1.0, 1.0, 0.0), Flown::Velocity(v), 0.4);
    assert!(lag.p.x > 1.0 && lag.p.x < 1.2, "{}", lag.p.x);
    assert!(wide.radius > sp.radius);
}

#[test]
fn a_full_state_setpoint_settles_where_its_errors_balance_its_feed_forward() {
    // Hovering on its setpoint: it stays.
    let still = Flown::FullState {
        p: Vector3::new(0.0, 0.0, 1.0),
        v: Vector3::zeros(),
        a: Vector3::zeros(),
    };
    let (s, _) = at(&seen(0.0, 1.0, 0.0), still, 1.5);
    assert!((s.p - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-9);
    // Flying at 1 m/s on a setpoint that moves at 1 m/s: the setpoint stops, the feed-forward
    // velocity does not; the loop settles kd v / kp = 0.5 m beyond it, and at the level-out it
    // still moves.
    let fly = Flown::FullState {
        p: Vector3::new(0.0, 0.0, 1.0),
        v: Vector3::new(1.0, 0.0, 0.0),
        a: Vector3::zeros(),
    };
    let (s, _) = at(&seen(0.0, 1.0, 1.0), fly, LEVEL_OUT_S);
    assert!(s.p.x > 0.3 && s.p.x < 0.6, "{}", s.p.x);
    assert!(s.v.x > 0.1, "{}", s.v.x);
    let (later, _) = at(&seen(0.0, 1.0, 1.0), fly, 1.5);
    assert!((later.p.x - s.p.x - s.v.x).abs() < 1e-9);
    assert!(
        (later.p.z - 1.0).abs() < 0.05,
        "its height held: {}",
        later.p.z
    );
}

#[test]
fn a_full_state_drone_is_held_by_its_loop_so_its_region_stays_narrow() {
    // Braking hard on a full-state setpoint when it went out of sight: the Mellinger loop
    // holds the miss to a displacement against its gains, and after the level-out only the
    // level's error acts. Its region is far narrower than an open-loop tilt's.
    let brake = Flown::FullState {
        p: Vector3::new(0.0, 0.0, 1.0),
        v: Vector3::zeros(),
        a: Vector3::new(-6.0, 0.0, 0.0),
    };
    let tilt = Flown::Attitude(Vector3::new(-6.0, 0.0, 0.0));
    let s = seen(0.0, 1.0, 0.0);
    let a = MODEL_ACCEL + TILT_ERROR * 6.0;
    let (_, held) = at(&s, brake, LEVEL_OUT_S);
    let (_, open) = at(&s, tilt, LEVEL_OUT_S);
    // Against kp on the heaviest airframe, at most a * m / kp with its overshoot.
    let settle = a * HEAVIEST_MASS / MELLINGER_KP.0;
    assert!(held.radius < 1.1 * settle, "{} vs {settle}", held.radius);
    assert!(
        held.radius < open.radius / 2.0,
        "{} vs {}",
        held.radius,
        open.radius
    );
    let (_, later) = at(&s, brake, 1.9);
    assert!(later.radius < 1.0, "{}", later.radius);
    assert!(later.growth >= 0.0);
}

#[test]
fn a_tilt_accelerates_it_until_levelled_then_it_keeps_the_speed_and_climbs() {
    let u = Vector3::new(2.0, 0.0, 0.0);
    let f = Flown::Attitude(u);
    let t1 = LEVEL_OUT_S + SETTLE_S;
    let (s, sp) = at(&seen(0.0, 1.0, 0.0), f, t1);
    assert!((s.p.x - t1 * t1).abs() < 1e-12);
    assert!((s.v.x - 2.0 * t1).abs() < 1e-12);
    let a = TILT_ERROR * 2.0 + MODEL_ACCEL;
    assert!((sp.radius - 0.5 * a * t1 * t1).abs() < 1e-12);
    let (later, sp2) = at(&seen(0.0, 1.0, 0.0), f, 1.5);
    assert!((later.p.x - s.p.x - 2.0 * t1 * (1.5 - t1)).abs() < 1e-12);
    // Level, it goes on at the speed the miss gave it, and a level not quite level acts on.
    let after = 1.5 - t1;
    let trim = 0.5 * MODEL_ACCEL * after * after;
    assert!((sp2.radius - sp.radius - a * t1 * after - trim).abs() < 1e-12);
    assert!(later.p.z > s.p.z, "the kept thrust lifts it once level");
    // A vertical command moves it vertically.
    let (up, _) = at(
        &seen(0.0, 1.0, 0.0),
        Flown::Attitude(Vector3::new(0.0, 0.0, 0.5)),
        0.4,
    );
    assert!((up.p.z - 1.0 - 0.5 * 0.5 * 0.16).abs() < 1e-12);
    // The growth is the radius' rate.
    let h = 1e-6;
    for t in [0.2, 0.9, 1.9] {
        let r = |t| at(&seen(0.0, 1.0, 0.0), f, t).1;
        let rate = (r(t + h).radius - r(t).radius) / h;
        assert!((rate - r(t).growth).abs() < 1e-4, "{t}: {rate}");
    }
}

#[test]
fn after_the_shutdown_and_the_fall_it_lies_on_the_floor_a_column() {
    let f = Flown::Velocity(Vector3::new(1.0, 0.0, 0.0));
    let (before, sp) = at(&seen(0.0, 1.0, 1.0), f, SHUTDOWN_S);
    assert_eq!(before.p.z, 1.0);
    assert!(sp.growth > 0.0);
    let (s, sp) = at(&seen(0.0, 1.0, 1.0), f, 10.0);
    assert_eq!(s.p.z, 0.0);
    assert_eq!(s.v, Vector3::zeros());
    assert_eq!((sp.below, sp.above, sp.growth), (0.0, CRASH_COLUMN, 0.0));
    // It went no further than it could fly before it hit the floor.
    assert!(s.p.x > SHUTDOWN_S && s.p.x < SHUTDOWN_S + 0.6, "{}", s.p.x);
    assert_eq!(at(&seen(0.0, 1.0, 1.0), f, 60.0), (s, sp));
}

#[test]
fn the_emergency_stop_watchdog_cuts_every_drone_after_a_second() {
    let armed = Cutoff::of(true);
    assert_eq!(Cutoff::of(false), QUIET);
    for f in [
        Flown::Velocity(Vector3::zeros()),
        Flown::Held,
        Flown::Landing {
            left_s: 10.0,
            floor_z: 0.0,
        },
    ] {
        let (s, sp) = whereabouts(&seen(0.0, 1.0, 0.0), f, 1.6, armed);
        assert_eq!(s.p.z, 0.0, "{f:?}");
        assert_eq!(sp.above, CRASH_COLUMN, "{f:?}");
        let (s, _) = whereabouts(&seen(0.0, 1.0, 0.0), f, 1.6, QUIET);
        assert_eq!(s.p.z, 1.0, "{f:?} flies on without the watchdog");
    }
}

#[test]
fn the_high_level_commander_holds_it_and_a_landing_ends_on_the_floor() {
    let (s, sp) = at(&seen(1.0, 1.0, 0.0), Flown::Held, 60.0);
    assert_eq!(s.p, Vector3::new(1.0, 0.0, 1.0));
    assert_eq!(sp.radius, HOLD_RADIUS);
    assert_eq!(sp.below, 1.0);
    let landing = Flown::Landing {
        left_s: 1.0,
        floor_z: 0.2,
    };
    let (up, sp) = at(&seen(1.0, 1.0, 0.0), landing, 0.5);
    assert_eq!((up.p.z, sp.below), (1.0, 1.0));
    let (down, sp) = at(&seen(1.0, 1.0, 0.0), landing, 1.0);
    assert_eq!(down.p, Vector3::new(1.0, 0.0, 0.2));
    assert_eq!((sp.above, sp.growth), (FLOOR_HEIGHT, 0.0));
    assert!(sp.radius <= HOLD_RADIUS);
}

#[test]
fn a_drone_someone_else_flies_goes_on_at_its_velocity_and_never_falls() {
    let (s, sp) = at(&seen(0.0, 1.0, 0.5), Flown::Free, 10.0);
    assert_eq!(s.p, Vector3::new(5.0, 0.0, 1.0));
    // Nothing holds it: what the model misses acts all along.
    assert!((sp.radius - 0.5 * MODEL_ACCEL * 100.0).abs() < 1e-9);
}

#[test]
fn an_estimate_without_a_fix_drifts_from_when_the_fix_was_lost() {
    assert_eq!(drift(1e-5), (0.0, 0.0));
    assert_eq!(drift(f64::NAN), (0.0, 0.0));
    assert_eq!(drift(f64::INFINITY), (0.0, 0.0));
    // 1.4 s after the fix, the vertical variance is q^2 dt t^3 / 3.
    let t: f64 = 1.4;
    let v = KALMAN_ACCEL_NOISE.powi(2) * KALMAN_NOISE_DT * t.powi(3) / 3.0;
    let (off, rate) = drift(v);
    assert!((off - 0.5 * IMU_DRIFT * t * t).abs() < 1e-9, "{off}");
    assert!((rate - IMU_DRIFT * t).abs() < 1e-9);
    let w = widened(Spread::POINT, (off, rate));
    assert_eq!(
        (w.radius, w.below, w.above, w.growth),
        (off, off, off, rate)
    );
    assert_eq!(widened(Spread::POINT, (0.0, 0.0)), Spread::POINT);
    // A Kalman filter just reset: not a lost fix's drift.
    assert_eq!(drift(100.0), (MAX_DRIFT, 0.0));
}

#[test]
fn either_guess_is_inside_the_region_of_both() {
    let f = Flown::Velocity(Vector3::new(1.0, 0.0, 0.0));
    let s = seen(0.0, 1.0, 1.0);
    let a = at(&s, f, 1.0);
    let b = at(&s, Flown::Held, 1.0);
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
        Flown::FullState {
            p: nan,
            v: nan,
            a: nan,
        },
        Flown::Velocity(nan),
        Flown::Attitude(nan),
        Flown::Landing {
            left_s: f64::NAN,
            floor_z: f64::NAN,
        },
        Flown::Held,
        Flown::Free,
    ] {
        let (s, _) = at(&bad, f, 1.0);
        assert!(s.p.x.is_nan(), "{f:?}");
        // A huge age: no endless loop, no panic.
        let _ = at(&seen(0.0, 1.0, 0.0), f, 1e300);
    }
    let f = Flown::Velocity(Vector3::new(0.5, 0.0, 0.0));
    let s = seen(0.0, 1.0, 0.5);
    assert_eq!(at(&s, f, f64::NAN), at(&s, f, 0.0));
}
