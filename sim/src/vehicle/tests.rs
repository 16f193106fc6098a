//! Flights at the packet level, without a radio: the firmware and the physics together.

use nalgebra::Vector3;

use super::*;
use crate::crtp::{Packet, port};
use crate::firmware::supervisor::State;

fn packet(p: u8, ch: u8, data: &[u8]) -> Packet {
    Packet::new(p, ch, data).unwrap()
}

fn takeoff(height: f32, duration: f32) -> Packet {
    let mut d = vec![7, 0];
    d.extend(height.to_le_bytes());
    d.extend(0f32.to_le_bytes());
    d.push(1);
    d.extend(duration.to_le_bytes());
    packet(port::HIGH_LEVEL_COMMANDER, 0, &d)
}

fn land(duration: f32) -> Packet {
    let mut d = vec![8, 0];
    d.extend(0f32.to_le_bytes());
    d.extend(0f32.to_le_bytes());
    d.push(1);
    d.extend(duration.to_le_bytes());
    packet(port::HIGH_LEVEL_COMMANDER, 0, &d)
}

fn position(x: f32, y: f32, z: f32) -> Packet {
    let mut d = vec![7];
    for v in [x, y, z, 0.0] {
        d.extend(v.to_le_bytes());
    }
    packet(port::GENERIC_SETPOINT, 0, &d)
}

fn run(v: &mut Vehicle, ms: u64) {
    for _ in 0..ms {
        v.step();
    }
}

fn vehicle(model: Model) -> Vehicle {
    Vehicle::new(VehicleConfig {
        model,
        start: Vector3::new(1.0, -1.0, 0.0),
        ..VehicleConfig::default()
    })
}

fn replies(v: &mut Vehicle) -> Vec<Packet> {
    let mut out = Vec::new();
    v.drain(&mut out);
    out
}

#[test]
fn takeoff_hover_setpoints_land_on_both_models() {
    for model in [Model::Quadrotor, Model::PointMass] {
        let mut v = vehicle(model);
        run(&mut v, 500);
        assert_eq!(v.firmware().supervisor().state(), State::ReadyToFly);
        v.receive(&takeoff(0.5, 2.0));
        let r = replies(&mut v);
        assert_eq!(r[0].payload(), &[7, 0, 0, 0], "take-off accepted");
        run(&mut v, 3000);
        let p = v.body().p;
        assert!(
            (p - Vector3::new(1.0, -1.0, 0.5)).norm() < 0.05,
            "{model:?} at {p:?}"
        );
        // Low-level setpoints take over from the planner.
        for _ in 0..200 {
            v.receive(&position(1.5, -1.0, 0.5));
            run(&mut v, 10);
        }
        let p = v.body().p;
        assert!(
            (p - Vector3::new(1.5, -1.0, 0.5)).norm() < 0.08,
            "{model:?} at {p:?}"
        );
        // Hand back to the high-level commander and land at once.
        v.receive(&packet(port::GENERIC_SETPOINT, 1, &[0, 0, 0, 0, 0]));
        v.receive(&land(2.0));
        run(&mut v, 3000);
        assert!(v.body().p.z < 0.02, "{model:?} landed at {:?}", v.body().p);
        assert_ne!(v.firmware().supervisor().state(), State::Locked);
    }
}

#[test]
fn watchdog_levels_out_then_cuts_the_motors_at_two_seconds() {
    let mut v = vehicle(Model::Quadrotor);
    run(&mut v, 500);
    v.receive(&takeoff(1.0, 2.0));
    run(&mut v, 2500);
    for _ in 0..100 {
        v.receive(&position(1.0, -1.0, 1.0));
        run(&mut v, 10);
    }
    // Setpoints stop now.
    let state_at = |ms: u64, v: &mut Vehicle| {
        run(v, ms);
        v.firmware().supervisor().state()
    };
    assert_eq!(state_at(400, &mut v), State::Flying);
    assert_eq!(state_at(300, &mut v), State::WarningLevelOut);
    assert!(v.body().p.z > 0.8, "levelling out keeps the height");
    assert_eq!(
        state_at(1400, &mut v),
        State::Locked,
        "2 s without setpoints"
    );
    run(&mut v, 1000);
    assert!(v.body().p.z < 0.01, "motors off: it fell");
    // Locked ignores further commands.
    v.receive(&takeoff(1.0, 1.0));
    assert_eq!(
        replies(&mut v).last().unwrap().payload()[3],
        crate::crtp::hlc::EBUSY
    );
}

#[test]
fn emergency_stop_locks() {
    let mut v = vehicle(Model::PointMass);
    run(&mut v, 500);
    v.receive(&takeoff(1.0, 1.0));
    run(&mut v, 1500);
    v.receive(&packet(port::SUPERVISOR, 1, &[0x03]));
    run(&mut v, 200);
    assert_eq!(v.firmware().supervisor().state(), State::Locked);
    run(&mut v, 1000);
    assert_eq!(v.body().p.z, 0.0);
}

#[test]
fn malformed_setpoint_reboots_the_firmware() {
    let mut v = vehicle(Model::PointMass);
    run(&mut v, 500);
    v.receive(&packet(port::GENERIC_SETPOINT, 0, &[6, 1, 2]));
    assert_eq!(v.firmware().reboots(), 1);
    assert_eq!(v.firmware().supervisor().state(), State::NotInitialized);
    // The stabilizer waits for the sensors' calibration, at least a second after boot.
    run(&mut v, 900);
    assert_eq!(v.firmware().supervisor().state(), State::NotInitialized);
    run(&mut v, 400);
    assert_eq!(v.firmware().supervisor().state(), State::ReadyToFly);
}

#[test]
fn a_firmware_restarted_in_flight_drops_it_until_its_sensors_are_calibrated() {
    let mut v = vehicle(Model::PointMass);
    run(&mut v, 500);
    v.receive(&takeoff(1.0, 1.0));
    run(&mut v, 1500);
    assert!(v.body().p.z > 0.9);
    v.receive(&packet(port::GENERIC_SETPOINT, 0, &[6, 1, 2]));
    assert_eq!(v.firmware().reboots(), 1);
    // A take-off right after the restart is not flown: nothing drives the motors yet.
    v.receive(&takeoff(1.0, 1.0));
    run(&mut v, 600);
    assert!(v.body().p.z < 0.01, "it fell: {}", v.body().p.z);
    // Its estimator has not run: the estimate reads zero, not where it lies (1, -1, 0).
    assert_eq!(v.firmware().telemetry().p, Vector3::zeros());
    // Calibrated once it lay still half a second past a second from boot: the estimate is
    // where it is, its variance the initial one, falling from there.
    run(&mut v, 1000);
    let t = v.firmware().telemetry();
    assert!((t.p - v.body().p).norm() < 0.01, "{}", t.p);
    assert!(t.var_pos.x > 1.0, "{}", t.var_pos);
}

#[test]
fn non_finite_setpoints_are_dropped() {
    let mut v = vehicle(Model::PointMass);
    run(&mut v, 500);
    v.receive(&takeoff(0.5, 1.0));
    run(&mut v, 1500);
    v.receive(&position(f32::NAN, 0.0, 0.5));
    run(&mut v, 20);
    assert!(v.body().p.iter().all(|x| x.is_finite()));
}

#[test]
fn same_seed_same_flight() {
    let fly = |seed| {
        let mut v = Vehicle::new(VehicleConfig {
            seed,
            position_noise: 0.01,
            ..VehicleConfig::default()
        });
        run(&mut v, 300);
        v.receive(&takeoff(0.5, 1.0));
        run(&mut v, 1500);
        v.body().p
    };
    assert_eq!(fly(3), fly(3));
    assert_ne!(fly(3), fly(4));
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Random packets on every port, short, long or of unknown type, interleaved with
        /// ticks: the firmware answers or stays silent, and never panics.
        #[test]
        fn random_packets_never_panic(
            packets in prop::collection::vec(
                (0u8..16, 0u8..4, prop::collection::vec(any::<u8>(), 0..31), 0u64..20),
                1..200,
            ),
            model in prop_oneof![Just(Model::Quadrotor), Just(Model::PointMass)],
        ) {
            let mut v = vehicle(model);
            run(&mut v, 300);
            let mut out = Vec::new();
            for (port, ch, data, gap) in packets {
                v.receive(&Packet::new(port, ch, &data).unwrap());
                run(&mut v, gap);
                v.drain(&mut out);
            }
            prop_assert!(out.iter().all(|p| p.payload().len() <= 30));
            prop_assert!(v.body().p.iter().all(|x| x.is_finite()));
        }
    }
}

mod structured_fuzz {
    use super::*;
    use proptest::prelude::*;

    /// A high-level command with a valid command byte and arbitrary fields.
    fn hl_packet() -> impl Strategy<Value = Packet> {
        (
            prop_oneof![
                Just(0u8),
                Just(3),
                Just(6),
                Just(7),
                Just(8),
                Just(9),
                Just(10),
                Just(12),
                Just(13)
            ],
            prop::collection::vec(any::<u8>(), 0..29),
            prop::collection::vec(
                prop_oneof![
                    any::<f32>(),
                    -10.0f32..10.0,
                    Just(0.0),
                    Just(1e30),
                    Just(f32::NAN)
                ],
                0..6,
            ),
        )
            .prop_map(|(cmd, head, floats)| {
                let mut d = vec![cmd];
                d.extend(head.iter().take(3));
                for f in floats {
                    d.extend(f.to_le_bytes());
                }
                d.truncate(30);
                Packet::new(port::HIGH_LEVEL_COMMANDER, 0, &d).unwrap()
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]
        /// Valid high-level commands with arbitrary fields (zero-piece trajectories, huge
        /// durations, NaN heights), with supervisor queries and ticks in between: no panic.
        #[test]
        fn high_level_commands_with_any_fields(
            cmds in prop::collection::vec((hl_packet(), 0u64..50), 1..40),
            model in prop_oneof![Just(Model::Quadrotor), Just(Model::PointMass)],
        ) {
            let mut v = vehicle(model);
            run(&mut v, 300);
            let info = packet(port::SUPERVISOR, 0, &[0x0C]);
            for (p, gap) in cmds {
                v.receive(&p);
                v.receive(&info);
                run(&mut v, gap);
            }
            let mut out = Vec::new();
            v.drain(&mut out);
            prop_assert!(v.body().p.iter().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn zero_piece_trajectory_is_refused() {
        let mut v = vehicle(Model::PointMass);
        run(&mut v, 300);
        v.receive(&packet(
            port::HIGH_LEVEL_COMMANDER,
            0,
            &[6, 0, 1, 0, 0, 0, 0, 0, 0],
        ));
        let mut start = vec![13, 0, 1, 1, 0, 0];
        start.extend(1.0f32.to_le_bytes());
        v.receive(&packet(port::HIGH_LEVEL_COMMANDER, 0, &start));
        let r = replies(&mut v);
        assert_eq!(r.last().unwrap().payload()[3], crate::crtp::hlc::ENOEXEC);
    }

    #[test]
    fn arm_request_without_its_byte_changes_nothing() {
        let mut v = vehicle(Model::PointMass);
        run(&mut v, 300);
        v.receive(&packet(port::PLATFORM, 0, &[1]));
        assert_eq!(replies(&mut v).last().unwrap().payload(), &[1, 0, 1]);
        assert!(v.firmware().supervisor().is_armed());
    }
}

#[test]
fn the_point_mass_follows_a_velocity_setpoint_through_the_velocity_loop() {
    // The ground station's velocity mode sends v + u / 4 to make the drone accelerate at u.
    let mut b = crate::physics::BodyState::at_rest(Vector3::new(0.0, 0.0, 1.0));
    b.v = Vector3::new(0.5, 0.0, 0.0);
    let u = Vector3::new(1.0, -2.0, 0.5);
    let sp = Setpoint::Velocity {
        v: b.v + u / VELOCITY_LOOP_GAIN,
        body: false,
        yaw_rate: 0.0,
        z: None,
    };
    point_mass_step(&mut b, &sp, true, 0.027, 0.001);
    assert!((b.a - u).norm() < 1e-12, "{:?}", b.a);
    // Held long enough, the velocity settles on the setpoint's.
    for _ in 0..5000 {
        point_mass_step(&mut b, &sp, false, 0.027, 0.001);
    }
    assert!((b.v - (Vector3::new(0.5, 0.0, 0.0) + u / VELOCITY_LOOP_GAIN)).norm() < 1e-6);
    // A height to hold is held exactly, whatever the vertical velocity asked.
    let hold = Setpoint::Velocity {
        v: Vector3::new(0.0, 0.0, 3.0),
        body: false,
        yaw_rate: 0.0,
        z: Some(0.7),
    };
    point_mass_step(&mut b, &hold, true, 0.027, 0.001);
    assert_eq!((b.p.z, b.v.z), (0.7, 0.0));
}

#[test]
fn a_lost_fix_drifts_the_estimate_grows_its_variance_and_heals() {
    let mut v = vehicle(Model::PointMass);
    run(&mut v, 4000);
    let error = |v: &Vehicle| (v.firmware().telemetry().p - v.body().p).norm();
    let var = |v: &Vehicle| v.firmware().telemetry().var_pos;
    assert!(error(&v) < 0.01);
    let before = var(&v);
    v.lose_fix(2.0);
    run(&mut v, 2000);
    // Half the acceleration error times t^2: 0.5 * 0.158 * 4 = 0.32 m.
    assert!((0.28..0.36).contains(&error(&v)), "{}", error(&v));
    let grown = var(&v) - before;
    let xy = crate::firmware::system::unfixed_variance(0.5, 2.0);
    assert!(
        (grown.x - xy).abs() < 1e-4 && (grown.y - xy).abs() < 1e-4,
        "{grown}"
    );
    assert!((grown.z - 4.0 * xy).abs() < 4e-4, "{grown}");
    run(&mut v, 1000);
    assert!(error(&v) < 0.01, "back within a second: {}", error(&v));
    assert!((var(&v) - before).norm() < 1e-6, "{}", var(&v));
}

/// An external position packet (localization port, channel 0: x, y, z as f32).
fn extpos(p: Vector3<f64>) -> Packet {
    let mut d = Vec::new();
    for c in [p.x, p.y, p.z] {
        d.extend((c as f32).to_le_bytes());
    }
    packet(port::LOCALIZATION, 0, &d)
}

#[test]
fn external_positions_hold_the_estimate_through_a_lost_fix_and_move_it_where_they_say() {
    let mut v = vehicle(Model::PointMass);
    run(&mut v, 4000);
    let error = |v: &Vehicle| v.firmware().telemetry().p - v.body().p;
    let var = |v: &Vehicle| v.firmware().telemetry().var_pos;
    let before = var(&v);
    // The onboard fix lost for 2 s, motion capture at 100 Hz: no drift (without them,
    // 0.32 m: the test above).
    v.lose_fix(2.0);
    for _ in 0..200 {
        let at = v.body().p;
        v.receive(&extpos(at));
        run(&mut v, 10);
        assert!(error(&v).norm() < 0.01, "{}", error(&v));
    }
    assert!(
        (var(&v) - before).norm() < 1e-6,
        "measured, not unfixed: {}",
        var(&v)
    );
    // A motion-capture frame 10 cm off on x (a wrong origin): within a third of a second the
    // estimate settles half way there, the onboard fix, back, pulling the other way.
    for _ in 0..30 {
        let at = v.body().p + Vector3::new(0.1, 0.0, 0.0);
        v.receive(&extpos(at));
        run(&mut v, 10);
    }
    let off = error(&v);
    assert!(
        (0.04..0.06).contains(&off.x) && off.yz().norm() < 0.01,
        "{off}"
    );
    // Not a number: dropped.
    v.receive(&extpos(Vector3::new(f64::NAN, 0.0, 0.0)));
    run(&mut v, 1);
    assert!(error(&v).iter().all(|c| c.is_finite()));
}
