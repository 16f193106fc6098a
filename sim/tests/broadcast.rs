//! Broadcasts: one packet from a radio, no acknowledgement, to every virtual Crazyflie on its
//! channel that is in reach, with or without an open link (the firmware's broadcast address).

use std::time::Duration;

use cfbridge_sim::crtp::Packet;
use cfbridge_sim::firmware::supervisor::State;
use cfbridge_sim::link::{SimAddress, World, WorldConfig};
use cfbridge_sim::vehicle::{Model, VehicleConfig};
use nalgebra::Vector3;

fn at(radio: u8, channel: u8, last: u8) -> SimAddress {
    SimAddress {
        radio,
        channel,
        address: [0xE7, 0xE7, 0xE7, 0xE7, last],
    }
}

#[tokio::test(start_paused = true)]
async fn an_emergency_stop_broadcast_reaches_every_drone_on_its_radio_and_channel_in_reach() {
    let w = World::new(WorldConfig::default());
    let drones = [
        at(0, 80, 1),
        at(0, 80, 2),
        at(0, 80, 3),
        at(0, 90, 4),
        at(1, 80, 5),
    ];
    for (k, a) in drones.iter().enumerate() {
        let config = VehicleConfig {
            model: Model::PointMass,
            start: Vector3::new(k as f64, 0.0, 0.0),
            ..VehicleConfig::default()
        };
        w.add(*a, config).unwrap();
    }
    w.cut(&drones[2], true).unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let state = |a: &SimAddress| w.with(a, |v| v.firmware().supervisor().state()).unwrap();
    assert_ne!(state(&drones[0]), State::Locked, "booted");
    // Supervisor port 9, channel 1: [0x03] is the emergency stop.
    let estop = Packet::new(9, 1, &[0x03]).unwrap();
    assert_eq!(
        w.broadcast(0, 80, &estop),
        2,
        "drones 1 and 2: 3 is cut off"
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(state(&drones[0]), State::Locked);
    assert_eq!(state(&drones[1]), State::Locked);
    for a in &drones[2..] {
        assert_ne!(state(a), State::Locked, "{a} did not get it");
    }
    let heard = |a: &SimAddress| w.with(a, |v| v.firmware().broadcasts()).unwrap();
    assert_eq!(drones.map(|a| heard(&a)), [1, 1, 0, 0, 0]);
}
