//! The unmodified crazyflie-lib 0.8.2 against a virtual Crazyflie over the simulated radio, in
//! virtual time: connect (TOC fetch, then a cached second connect), params, a 100 Hz log block
//! of the state estimate, take-off with the high-level commander, full-state setpoints,
//! landing, and the watchdog cutting the motors 2 s after the setpoints stop.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use cfbridge_sim::firmware::supervisor::State;
use cfbridge_sim::link::{SimAddress, SimConnection, World, WorldConfig};
use cfbridge_sim::vehicle::{Model, VehicleConfig};
use crazyflie_lib::subsystems::log::LogPeriod;
use crazyflie_lib::{Crazyflie, TocCache, Value};
use nalgebra::Vector3;
use tokio::time::{sleep, timeout};

#[derive(Clone, Default)]
struct MemoryCache {
    tocs: Arc<Mutex<HashMap<Vec<u8>, String>>>,
    hits: Arc<Mutex<usize>>,
}

impl TocCache for MemoryCache {
    fn get_toc(&self, key: &[u8]) -> Option<String> {
        let found = self.tocs.lock().unwrap().get(key).cloned();
        if found.is_some() {
            *self.hits.lock().unwrap() += 1;
        }
        found
    }

    fn store_toc(&self, key: &[u8], toc: &str) {
        self.tocs
            .lock()
            .unwrap()
            .insert(key.to_vec(), toc.to_string());
    }
}

const ADDR: SimAddress = SimAddress {
    radio: 0,
    channel: 80,
    address: [0xE7, 0xE7, 0xE7, 0xE7, 0x01],
};

async fn connect(world: &World, cache: MemoryCache) -> Crazyflie {
    let link = SimConnection::new(world.open(&ADDR).unwrap()).into_connection();
    timeout(
        Duration::from_secs(10),
        Crazyflie::connect_from_link(link, cache),
    )
    .await
    .expect("connect within 10 s")
    .expect("connect")
}

fn world(model: Model) -> World {
    let w = World::new(WorldConfig::default());
    w.add(
        ADDR,
        VehicleConfig {
            model,
            start: Vector3::new(0.5, -0.5, 0.0),
            ..VehicleConfig::default()
        },
    )
    .unwrap();
    w
}

#[tokio::test(start_paused = true)]
async fn connect_params_log_fly_land() {
    let w = world(Model::Quadrotor);
    let cache = MemoryCache::default();
    let cf = connect(&w, cache.clone()).await;
    assert!(cf.log.names().contains(&"stateEstimate.z".to_string()));
    assert!(cf.param.names().len() > 20);
    assert_eq!(*cache.hits.lock().unwrap(), 0);
    assert_eq!(
        cache.tocs.lock().unwrap().len(),
        2,
        "log and param TOCs cached apart"
    );
    cf.disconnect().await;

    // The second connect is served from the cache.
    let cf = connect(&w, cache.clone()).await;
    assert_eq!(*cache.hits.lock().unwrap(), 2);

    // Params.
    assert_eq!(
        cf.param.get::<u8>("stabilizer.controller").await.unwrap(),
        1
    );
    cf.param.set("hlCommander.vtoff", 0.7f32).await.unwrap();
    assert_eq!(cf.param.get::<f32>("hlCommander.vtoff").await.unwrap(), 0.7);
    assert!(!cf.param.is_writable("firmware.modified").unwrap());
    cf.param.set("stabilizer.controller", 2u8).await.unwrap();
    assert_eq!(
        w.with(&ADDR, |v| v.firmware().params().f("stabilizer.controller"))
            .unwrap(),
        2.0
    );

    // A 100 Hz log block of the state estimate.
    let mut block = cf.log.create_block().await.unwrap();
    for v in [
        "stateEstimate.x",
        "stateEstimate.y",
        "stateEstimate.z",
        "pm.vbat",
    ] {
        block.add_variable(v).await.unwrap();
    }
    let stream = block
        .start(LogPeriod::from_millis(10).unwrap())
        .await
        .unwrap();
    let a = stream.next().await.unwrap();
    let b = stream.next().await.unwrap();
    assert_eq!(b.timestamp - a.timestamp, 10);
    let x = |d: &crazyflie_lib::subsystems::log::LogData, k: &str| match d.data[k] {
        Value::F32(v) => v,
        ref other => panic!("{other:?}"),
    };
    assert!((x(&a, "stateEstimate.x") - 0.5).abs() < 0.01);
    assert!(x(&a, "pm.vbat") > 3.7);

    // Take off with the high-level commander.
    cf.high_level_commander
        .take_off(0.5, None, 2.0, None)
        .await
        .unwrap();
    sleep(Duration::from_secs(3)).await;
    let mut last = stream.next().await.unwrap();
    while let Ok(Ok(d)) = timeout(Duration::from_millis(1), stream.next()).await {
        last = d;
    }
    assert!(
        last.timestamp as u64 + 20 >= w.now_ms(),
        "the stream kept up"
    );
    assert!(
        (x(&last, "stateEstimate.z") - 0.5).abs() < 0.05,
        "{:?}",
        last.data
    );
    assert_eq!(
        w.with(&ADDR, |v| v.firmware().supervisor().state())
            .unwrap(),
        State::Flying
    );

    // Full-state setpoints at 100 Hz along a short line.
    for k in 0..200 {
        let t = k as f32 * 0.01;
        cf.commander
            .setpoint_full_state(
                [0.5 + 0.1 * t, -0.5, 0.5],
                [0.1, 0.0, 0.0],
                [0.0; 3],
                [0.0, 0.0, 0.0, 1.0],
                [0.0; 3],
            )
            .await
            .unwrap();
        sleep(Duration::from_millis(10)).await;
    }
    let p = w.body(&ADDR).unwrap().p;
    assert!((p - Vector3::new(0.7, -0.5, 0.5)).norm() < 0.06, "at {p:?}");

    // Back to the high-level commander, and land at once.
    cf.commander.notify_setpoint_stop(0).await.unwrap();
    cf.high_level_commander
        .land(0.0, None, 2.0, None)
        .await
        .unwrap();
    // A controlled descent, not a fall: a 2 s landing from 0.5 m peaks near 0.55 m/s.
    let mut fastest: f64 = 0.0;
    for _ in 0..60 {
        sleep(Duration::from_millis(50)).await;
        fastest = fastest.max(-w.body(&ADDR).unwrap().v.z);
    }
    assert!(fastest < 0.8, "came down at {fastest:.2} m/s");
    assert!(w.body(&ADDR).unwrap().p.z < 0.02);
    cf.disconnect().await;
}

#[tokio::test(start_paused = true)]
async fn watchdog_cuts_the_motors_two_seconds_after_setpoints_stop() {
    let w = world(Model::Quadrotor);
    let cf = connect(&w, MemoryCache::default()).await;
    sleep(Duration::from_millis(500)).await;
    cf.high_level_commander
        .take_off(1.0, None, 2.0, None)
        .await
        .unwrap();
    sleep(Duration::from_millis(2500)).await;
    for _ in 0..100 {
        cf.commander
            .setpoint_position(0.5, -0.5, 1.0, 0.0)
            .await
            .unwrap();
        sleep(Duration::from_millis(10)).await;
    }
    let state = |w: &World| {
        w.with(&ADDR, |v| v.firmware().supervisor().state())
            .unwrap()
    };
    sleep(Duration::from_millis(1900)).await;
    assert_eq!(state(&w), State::WarningLevelOut);
    assert!(w.body(&ADDR).unwrap().p.z > 0.8);
    sleep(Duration::from_millis(300)).await;
    assert_eq!(state(&w), State::Locked);
    sleep(Duration::from_millis(800)).await;
    assert!(w.body(&ADDR).unwrap().p.z < 0.01, "fell: motors off");
    cf.disconnect().await;
}

#[tokio::test(start_paused = true)]
async fn a_cut_link_times_out_and_the_library_sees_it() {
    let w = world(Model::PointMass);
    let cf = connect(&w, MemoryCache::default()).await;
    assert!(cf.link_service.ping().await.is_ok());
    w.cut(&ADDR, true).unwrap();
    let closed = timeout(Duration::from_secs(5), cf.wait_disconnect()).await;
    assert!(closed.is_ok(), "the link reports the loss");
}

#[tokio::test(start_paused = true)]
async fn a_link_opened_while_cut_connects_once_the_drone_answers() {
    let w = world(Model::PointMass);
    let cache = MemoryCache::default();
    let cf = connect(&w, cache.clone()).await;
    w.cut(&ADDR, true).unwrap();
    timeout(Duration::from_secs(5), cf.wait_disconnect())
        .await
        .expect("the cut link times out");
    // Opened while cut: it carries nothing until the drone answers again.
    let link = SimConnection::new(w.open(&ADDR).unwrap()).into_connection();
    let again = tokio::spawn(Crazyflie::connect_from_link(link, cache.clone()));
    sleep(Duration::from_millis(300)).await;
    assert!(!again.is_finished(), "nothing answers while cut");
    w.cut(&ADDR, false).unwrap();
    let cf2 = timeout(Duration::from_millis(500), again)
        .await
        .expect("connected soon after the link is back")
        .unwrap()
        .expect("connect");
    assert!(cf2.link_service.ping().await.is_ok());
    cf2.disconnect().await;

    // Cut for longer than crazyflie-link's timeout: the link opened meanwhile times out.
    w.cut(&ADDR, true).unwrap();
    let link = SimConnection::new(w.open(&ADDR).unwrap()).into_connection();
    let r = timeout(
        Duration::from_secs(3),
        Crazyflie::connect_from_link(link, cache),
    )
    .await
    .expect("the connect gives up");
    assert!(r.is_err(), "no connection to a drone out of reach");
}
