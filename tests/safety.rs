//! One test per safety rule, against the simulator in virtual time: geofence breach (that
//! drone lands, or all), a stale position sample (that drone holds and lands), a lost link
//! (the others go on around its last position, or all land), Ctrl-C (all land), a second
//! Ctrl-C (emergency stop), and the emergency-stop watchdog keepalive.

#[path = "common/recording.rs"]
mod recording;

use std::sync::Arc;
use std::time::Duration;

use cfbridge::mission::Mission;
use cfbridge::sim_server;
use cfbridge::station::events::{EventKind, FinalState, FlightOutcome, SafetyEvent};
use cfbridge::station::flight::{FlightOptions, FlightSummary, Operator, Phase, Progress, fly};
use cfbridge::station::transport::Transport;
use cfbridge_sim::firmware::planner::PlannerState;
use cfbridge_sim::firmware::supervisor::State;
use cfbridge_sim::link::{SimAddress, World};
use cfbridge_sim::vehicle::Model;
use tokio::sync::watch;

const PAPER: &str = include_str!("../config/paper.toml");

fn mission(text: &str) -> Mission {
    Mission::parse(text, "paper.toml").expect("valid mission")
}

fn addr(k: u8) -> SimAddress {
    SimAddress {
        radio: 0,
        channel: 80,
        address: [0xE7, 0xE7, 0xE7, 0xE7, k],
    }
}

/// Flies `m` on point masses; `during` runs alongside with the world, the progress and the
/// operator's channel.
async fn flight<F, Fut>(mut m: Mission, during: F) -> (FlightSummary, World)
where
    F: FnOnce(World, watch::Receiver<Progress>, watch::Sender<Operator>) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let world = sim_server::simulate(&mut m, Model::PointMass, 1).unwrap();
    let (op_tx, op_rx) = watch::channel(Operator::Fly);
    let (pr_tx, pr_rx) = watch::channel(Progress::default());
    let side = tokio::spawn(during(world.clone(), pr_rx, op_tx));
    static RUN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let path = std::env::temp_dir().join(format!(
        "cfbridge-safety-{}-{}.mcap",
        std::process::id(),
        RUN.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
    ));
    let recorder = Arc::new(std::sync::Mutex::new(
        cfbridge::record::Recorder::create(&path, cfbridge::record::Flush::LogTime).unwrap(),
    ));
    let opts = FlightOptions {
        operator: Some(op_rx),
        progress: Some(pr_tx),
        recorder: Some(recorder.clone()),
        ..FlightOptions::default()
    };
    let summary = fly(&m, Arc::new(Transport::new(Some(world.clone()))), &opts)
        .await
        .expect("the flight itself succeeds");
    side.abort();
    // Whatever went wrong in the air, the recording replays to the bit and reports the
    // numbers the flight printed.
    recorder.lock().unwrap().finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    recording::assert_messages_match_their_schemas(&bytes);
    // Every safety event of the flight is in the recording, those after the law phase too.
    let recorded: Vec<SafetyEvent> = cfbridge::replay::read_topics(&path, |t| t == "/safety")
        .unwrap()
        .messages
        .iter()
        .map(|(_, data)| serde_json::from_slice(data).unwrap())
        .collect();
    assert_eq!(recorded, summary.safety_events);
    let replayed = cfbridge::replay::replay(&path).unwrap();
    assert_eq!(replayed.mismatch, None, "{:?}", summary.safety_events);
    assert_eq!(replayed.ticks as u64, summary.ticks);
    let report = cfbridge::report::report(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(
        report.metrics, summary.metrics,
        "{:?}",
        summary.safety_events
    );
    (summary, world)
}

async fn law_time(p: &mut watch::Receiver<Progress>, t: f64) {
    while !(p.borrow().phase == Phase::Law && p.borrow().law_time >= t) {
        if p.changed().await.is_err() {
            return;
        }
    }
}

/// Drone `k` out of reach for `ms` (its radio link cut), from law time `t`.
async fn cut_for(w: &World, p: &mut watch::Receiver<Progress>, k: u8, t: f64, ms: u64) {
    law_time(p, t).await;
    w.cut(&addr(k), true).unwrap();
    tokio::time::sleep(Duration::from_millis(ms)).await;
    w.cut(&addr(k), false).unwrap();
}

fn z(w: &World, k: u8) -> f64 {
    w.body(&addr(k)).unwrap().p.z
}

/// How many events of `kind` the flight had (about `drone`, if given).
fn events(s: &FlightSummary, kind: EventKind, drone: Option<&str>) -> usize {
    s.safety_events
        .iter()
        .filter(|e| e.kind == kind && (drone.is_none() || e.drone.as_deref() == drone))
        .count()
}

/// Every final state, in name order.
fn finals(s: &FlightSummary) -> Vec<FinalState> {
    s.final_state.values().copied().collect()
}

#[tokio::test(start_paused = true)]
async fn geofence_breach_lands_that_drone_and_the_others_go_on() {
    // The room ends at x = 0.5: the line leg takes the leading agents (cf1, cf3) out. (The
    // law alone: the separation filter holds agents inside the geofence.)
    let text = PAPER
        .replace(
            "geofence_max = [3.5, 2.5, 2.5]",
            "geofence_max = [0.5, 2.5, 2.5]",
        )
        .replace("mode = \"centralised\"", "mode = \"off\"");
    let (s, w) = flight(mission(&text), |_, _, _| async {}).await;
    assert!(
        events(&s, EventKind::Geofence, Some("cf1")) >= 1,
        "{:?}",
        s.safety_events
    );
    // The others went on without cf1 until they reached the wall too; with no agent left
    // in the formation, the law phase ended.
    let t = |d: &str| {
        s.safety_events
            .iter()
            .find(|e| e.kind == EventKind::Geofence && e.drone.as_deref() == Some(d))
            .and_then(|e| e.t)
            .unwrap_or_else(|| panic!("{d} breached: {:?}", s.safety_events))
    };
    assert!(t("cf2") > t("cf1") + 1.0, "{:?}", s.safety_events);
    assert_eq!(events(&s, EventKind::EarlyLanding, None), 1);
    assert!(s.ticks > 1900 && s.ticks < 2801, "{}", s.ticks);
    assert_eq!(s.outcome, FlightOutcome::SafetyLanding);
    assert_eq!(finals(&s), [FinalState::Landed; 5]);
    for k in 1..=4 {
        assert!(z(&w, k) < 0.05, "cf{k} is down at the end");
    }
}

#[tokio::test(start_paused = true)]
async fn the_separation_filter_holds_the_agents_inside_the_geofence() {
    // The same room with the filter on: the agents stop at the wall instead of leaving.
    let text = PAPER.replace(
        "geofence_max = [3.5, 2.5, 2.5]",
        "geofence_max = [0.5, 2.5, 2.5]",
    );
    let (s, w) = flight(mission(&text), |_, _, _| async {}).await;
    assert_eq!(
        events(&s, EventKind::Geofence, None),
        0,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.ticks, 2801, "the mission went on");
    assert_eq!(s.outcome, FlightOutcome::Completed);
    for k in 1..=4 {
        assert!(z(&w, k) < 0.05, "cf{k} is down at the end");
    }
}

#[tokio::test(start_paused = true)]
async fn geofence_breach_can_land_everyone() {
    let text = PAPER
        .replace(
            "geofence_max = [3.5, 2.5, 2.5]",
            "geofence_max = [0.5, 2.5, 2.5]",
        )
        .replace("on_breach = \"land-drone\"", "on_breach = \"land-all\"")
        .replace("mode = \"centralised\"", "mode = \"off\"");
    let (s, w) = flight(mission(&text), |_, _, _| async {}).await;
    assert_eq!(
        events(&s, EventKind::LandAll, None),
        1,
        "{:?}",
        s.safety_events
    );
    assert!(s.ticks < 2801);
    assert_eq!(s.outcome, FlightOutcome::SafetyLanding);
    for k in 1..=5 {
        assert!(z(&w, k) < 0.05, "drone {k} landed");
    }
}

#[tokio::test(start_paused = true)]
async fn stale_positions_make_that_drone_hold_and_land() {
    // cf3's radio goes quiet for 0.6 s at law time 5 s: its samples age past 0.25 s.
    // Once down, it stays down: its planner never plans another landing from the floor.
    let relanded = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let seen = relanded.clone();
    let (s, w) = flight(mission(PAPER), |w, mut p, _| async move {
        cut_for(&w, &mut p, 3, 5.0, 600).await;
        law_time(&mut p, 10.0).await;
        while p.borrow().law_time < 20.0 {
            let state = w.with(&addr(3), |v| v.firmware().planner_state()).unwrap();
            if state == PlannerState::Landing {
                seen.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    assert_eq!(
        relanded.load(std::sync::atomic::Ordering::SeqCst),
        0,
        "a land was sent again after touchdown"
    );
    assert_eq!(
        events(&s, EventKind::StalePosition, Some("cf3")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(
        events(&s, EventKind::LinkLost, None),
        0,
        "0.6 s is not a lost link"
    );
    assert_eq!(
        s.final_state["cf3"],
        FinalState::Landed,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.ticks, 2801);
    assert!(z(&w, 3) < 0.05, "cf3 landed");
}

#[tokio::test(start_paused = true)]
async fn a_lost_link_leaves_an_obstacle_and_the_others_go_on() {
    let (s, w) = flight(mission(PAPER), |w, mut p, _| async move {
        law_time(&mut p, 16.0).await;
        w.cut(&addr(2), true).unwrap();
    })
    .await;
    assert_eq!(
        events(&s, EventKind::LinkLost, Some("cf2")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.ticks, 2801, "the others flew the mission");
    assert_eq!(s.final_state["cf2"], FinalState::Lost);
    assert_eq!(s.final_state["cf1"], FinalState::Landed);
    assert_eq!(s.outcome, FlightOutcome::SafetyLanding);
    assert!(z(&w, 1) < 0.05 && z(&w, 3) < 0.05 && z(&w, 4) < 0.05);
    // cf2's own firmware: setpoints stopped, so its watchdog cut it after 2 s.
    let st = w
        .with(&addr(2), |v| v.firmware().supervisor().state())
        .unwrap();
    assert_eq!(st, State::Locked);
}

#[tokio::test(start_paused = true)]
async fn a_link_back_within_the_watchdogs_window_is_reconnected_and_landed() {
    // cf2 out of reach for 1.3 s: crazyflie-link declares its link dead after 1 s, the
    // station connects again as soon as it answers, before the firmware's 2 s watchdog cuts
    // the motors, and lands it. The others fly on.
    let (s, w) = flight(mission(PAPER), |w, mut p, _| async move {
        cut_for(&w, &mut p, 2, 16.0, 1300).await;
    })
    .await;
    assert_eq!(
        events(&s, EventKind::LinkLost, Some("cf2")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(
        events(&s, EventKind::Reconnected, Some("cf2")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.ticks, 2801, "the others flew the mission");
    assert_eq!(finals(&s), [FinalState::Landed; 5], "{:?}", s.safety_events);
    assert_eq!(s.outcome, FlightOutcome::SafetyLanding);
    let st = w
        .with(&addr(2), |v| v.firmware().supervisor().state())
        .unwrap();
    assert_ne!(st, State::Locked, "landed before its watchdog cut it");
    assert!(z(&w, 2) < 0.05, "cf2 landed");
}

#[tokio::test(start_paused = true)]
async fn a_link_back_after_the_watchdog_says_the_drone_is_locked() {
    // cf2 out of reach for 2.3 s: its watchdog has cut the motors (it fell) by the time its
    // link is back; the station finds it locked instead of calling it lost.
    let (s, w) = flight(mission(PAPER), |w, mut p, _| async move {
        cut_for(&w, &mut p, 2, 16.0, 2300).await;
    })
    .await;
    assert_eq!(
        events(&s, EventKind::Reconnected, Some("cf2")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(
        events(&s, EventKind::Locked, Some("cf2")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.final_state["cf2"], FinalState::Locked);
    assert_eq!(s.final_state["cf1"], FinalState::Landed);
    assert!(z(&w, 2) < 0.05, "it fell");
}

#[tokio::test(start_paused = true)]
async fn a_link_back_to_a_restarted_firmware_says_the_drone_fell() {
    // cf2 restarts while out of reach (its motors stop: it falls); once its link is back the
    // station sees its clock went back, sets its parameters again, and calls it out.
    let (s, w) = flight(mission(PAPER), |w, mut p, _| async move {
        law_time(&mut p, 16.0).await;
        w.cut(&addr(2), true).unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        w.with_mut(&addr(2), |v| v.firmware_mut().restart())
            .unwrap();
        tokio::time::sleep(Duration::from_millis(1000)).await;
        w.cut(&addr(2), false).unwrap();
    })
    .await;
    assert_eq!(
        events(&s, EventKind::Rebooted, Some("cf2")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.final_state["cf2"], FinalState::Crashed);
    assert_eq!(s.final_state["cf1"], FinalState::Landed);
    let controller = w
        .with(&addr(2), |v| {
            v.firmware().params().f("stabilizer.controller")
        })
        .unwrap();
    assert_eq!(controller, 2.0, "set again after the restart (Mellinger)");
    assert!(z(&w, 2) < 0.05, "it fell");
}

#[tokio::test(start_paused = true)]
async fn the_obstacle_drones_lost_link_is_reported() {
    // The obstacle drone (ob, address 5) flies no setpoints, yet its link's death is seen.
    let (s, _) = flight(mission(PAPER), |w, mut p, _| async move {
        law_time(&mut p, 16.0).await;
        w.cut(&addr(5), true).unwrap();
    })
    .await;
    assert_eq!(
        events(&s, EventKind::LinkLost, Some("ob")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.final_state["ob"], FinalState::Lost);
    assert_eq!(s.final_state["cf1"], FinalState::Landed);
    assert_eq!(s.outcome, FlightOutcome::SafetyLanding);
}

#[tokio::test(start_paused = true)]
async fn a_lost_link_can_land_everyone() {
    let text = PAPER.replace("on_link_lost = \"obstacle\"", "on_link_lost = \"land-all\"");
    let (s, w) = flight(mission(&text), |w, mut p, _| async move {
        law_time(&mut p, 16.0).await;
        w.cut(&addr(2), true).unwrap();
    })
    .await;
    assert_eq!(
        events(&s, EventKind::LandAll, None),
        1,
        "{:?}",
        s.safety_events
    );
    assert!(s.ticks < 2801);
    assert_eq!(s.final_state["cf2"], FinalState::Lost);
    for k in [1, 3, 4, 5] {
        assert!(z(&w, k) < 0.05, "drone {k} landed");
    }
}

#[tokio::test(start_paused = true)]
async fn ctrl_c_lands_everyone() {
    let (s, w) = flight(mission(PAPER), |_, mut p, op| async move {
        law_time(&mut p, 3.0).await;
        let _ = op.send(Operator::Land);
    })
    .await;
    assert!(s.ticks < 400, "stopped at about 3 s: {} ticks", s.ticks);
    assert_eq!(events(&s, EventKind::EarlyLanding, None), 1);
    assert_eq!(events(&s, EventKind::OperatorLand, None), 1);
    assert_eq!(s.outcome, FlightOutcome::OperatorAbort);
    assert_eq!(finals(&s), [FinalState::Landed; 5]);
    for k in 1..=5 {
        assert!(z(&w, k) < 0.05, "drone {k} landed");
        let st = w
            .with(&addr(k), |v| v.firmware().supervisor().state())
            .unwrap();
        assert_ne!(st, State::Locked, "a landing, not a stop");
    }
}

#[tokio::test(start_paused = true)]
async fn second_ctrl_c_stops_every_motor() {
    let (s, w) = flight(mission(PAPER), |_, mut p, op| async move {
        law_time(&mut p, 3.0).await;
        let _ = op.send(Operator::Land);
        tokio::time::sleep(Duration::from_millis(300)).await;
        let _ = op.send(Operator::EmergencyStop);
    })
    .await;
    assert!(
        events(&s, EventKind::EmergencyStop, None) >= 1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.outcome, FlightOutcome::EmergencyStop);
    assert_eq!(finals(&s), [FinalState::Locked; 5]);
    tokio::time::sleep(Duration::from_millis(300)).await;
    for k in 1..=5 {
        let st = w
            .with(&addr(k), |v| v.firmware().supervisor().state())
            .unwrap();
        assert_eq!(st, State::Locked, "drone {k}");
        // Unicast and by broadcast: three rounds of five, as Crazyswarm2 repeats them.
        let heard = w.with(&addr(k), |v| v.firmware().broadcasts()).unwrap();
        assert_eq!(heard, 15, "drone {k}'s broadcasts");
    }
}

#[tokio::test(start_paused = true)]
async fn emergency_stop_keepalive() {
    let text = PAPER.replace("estop_keepalive = false", "estop_keepalive = true");
    let (s, w) = flight(mission(&text), |_, _, _| async {}).await;
    assert_eq!(s.ticks, 2801, "the keepalive kept every drone flying");
    assert!(s.safety_events.is_empty(), "{:?}", s.safety_events);
    assert_eq!(s.outcome, FlightOutcome::Completed);
    // The station falls silent: the watchdog's emergency stop takes effect once the landed
    // drones leave Landed (3 s), and locks them until reboot.
    tokio::time::sleep(Duration::from_secs(5)).await;
    for k in 1..=5 {
        let st = w
            .with(&addr(k), |v| v.firmware().supervisor().state())
            .unwrap();
        assert_eq!(st, State::Locked, "drone {k}");
    }
}

#[tokio::test(start_paused = true)]
async fn without_the_keepalive_a_silent_station_stops_nothing() {
    let (_, w) = flight(mission(PAPER), |_, _, _| async {}).await;
    tokio::time::sleep(Duration::from_secs(5)).await;
    let st = w
        .with(&addr(1), |v| v.firmware().supervisor().state())
        .unwrap();
    assert_eq!(st, State::ReadyToFly);
}

/// The paper's mission with cf4 pointed at an address where no Crazyflie answers.
fn without_cf4(text: &str) -> (Mission, World) {
    let mut m = mission(text);
    let world = sim_server::simulate(&mut m, Model::PointMass, 1).unwrap();
    m.set_uri(3, "sim://0/80/2M/E7E7E7E7AA".parse().unwrap());
    (m, world)
}

#[tokio::test(start_paused = true)]
async fn a_missing_drone_aborts_by_default() {
    let (m, world) = without_cf4(PAPER);
    let err = fly(
        &m,
        Arc::new(Transport::new(Some(world))),
        &FlightOptions::default(),
    )
    .await
    .unwrap_err();
    assert!(err.to_string().contains("E7E7E7E7AA"), "{err}");
}

#[tokio::test(start_paused = true)]
async fn fly_without_leaves_a_missing_agent_as_an_obstacle() {
    let text = PAPER.replace("on_missing = \"abort\"", "on_missing = \"fly-without\"");
    let (m, world) = without_cf4(&text);
    let s = fly(
        &m,
        Arc::new(Transport::new(Some(world.clone()))),
        &FlightOptions::default(),
    )
    .await
    .unwrap();
    assert_eq!(s.connected, 4);
    assert_eq!(s.safety_events[0].kind, EventKind::NotConnected);
    assert_eq!(s.safety_events[0].drone.as_deref(), Some("cf4"));
    assert_eq!(s.final_state["cf4"], FinalState::NotFlown);
    assert_eq!(s.outcome, FlightOutcome::SafetyLanding);
    assert_eq!(s.ticks, 2801);
    // cf4 stood at (-1.0, 0.4, 0): the others kept clear of it.
    assert!(s.metrics.min_pair_distance_m > 0.0);
    assert_eq!(z(&world, 4), 0.0, "cf4 never flew");
}

#[tokio::test(start_paused = true)]
async fn a_drone_outside_the_geofence_fails_the_preflight_check() {
    let text = PAPER.replace(
        "geofence_min = [-3.5, -2.5, -0.1]",
        "geofence_min = [-1.5, -2.5, -0.1]",
    );
    let mut m = mission(&text);
    let world = sim_server::simulate(&mut m, Model::PointMass, 1).unwrap();
    let err = fly(
        &m,
        Arc::new(Transport::new(Some(world))),
        &FlightOptions::default(),
    )
    .await
    .unwrap_err();
    let e = err.to_string();
    assert!(
        e.contains("cf1: pre-flight check `inside the geofence` failed"),
        "{e}"
    );
}

/// Every Crazyflie of `world` built like a 2.1 Brushless or a Bolt: it waits to be armed.
fn needing_arming(world: &World) {
    for k in 1..=5 {
        world
            .with_mut(&addr(k), |v| {
                v.firmware_mut().supervisor_mut().set_auto_arm(false)
            })
            .unwrap();
    }
}

#[tokio::test(start_paused = true)]
async fn drones_that_need_arming_are_armed_last_and_fly() {
    let mut m = mission(PAPER);
    let world = sim_server::simulate(&mut m, Model::PointMass, 1).unwrap();
    needing_arming(&world);
    let armed = |w: &World| {
        (1..=5).all(|k| {
            w.with(&addr(k), |v| v.firmware().supervisor().is_armed())
                .unwrap()
        })
    };
    assert!(!armed(&world), "not armed before the flight");
    let s = fly(
        &m,
        Arc::new(Transport::new(Some(world.clone()))),
        &FlightOptions::default(),
    )
    .await
    .expect("flies");
    assert_eq!(s.outcome, FlightOutcome::Completed, "{:?}", s.safety_events);
    assert_eq!(finals(&s), [FinalState::Landed; 5]);
    assert_eq!(s.ticks, 2801);

    // A pre-flight check that fails leaves them unarmed: arming comes last.
    let text = PAPER.replace(
        "geofence_min = [-3.5, -2.5, -0.1]",
        "geofence_min = [-1.5, -2.5, -0.1]",
    );
    let mut m = mission(&text);
    let world = sim_server::simulate(&mut m, Model::PointMass, 1).unwrap();
    needing_arming(&world);
    let opts = FlightOptions::default();
    let err = fly(&m, Arc::new(Transport::new(Some(world.clone()))), &opts)
        .await
        .unwrap_err();
    assert!(err.to_string().contains("inside the geofence"), "{err}");
    assert!((1..=5).all(|k| {
        !world
            .with(&addr(k), |v| v.firmware().supervisor().is_armed())
            .unwrap()
    }));
}

#[tokio::test(start_paused = true)]
async fn a_setpoint_the_packet_cannot_carry_lands_that_drone() {
    // cf1 starts 40 m out (no geofence): its full-state setpoint's position does not fit 16-bit
    // millimetres, crazyflie-lib refuses to encode it. Its link is fine: it is landed, not lost.
    let text: String = PAPER
        .lines()
        .filter(|l| !l.starts_with("geofence_"))
        .collect::<Vec<_>>()
        .join("\n")
        .replace(
            "initial_position = [-2.0, -0.4, 0.0]",
            "initial_position = [40.0, -0.4, 0.0]",
        );
    let (s, w) = flight(mission(&text), |_, _, _| async {}).await;
    assert_eq!(
        events(&s, EventKind::SetpointRefused, Some("cf1")),
        1,
        "{:?}",
        s.safety_events
    );
    assert_eq!(
        events(&s, EventKind::LinkLost, None),
        0,
        "{:?}",
        s.safety_events
    );
    assert_eq!(s.final_state["cf1"], FinalState::Landed);
    assert_eq!(s.outcome, FlightOutcome::SafetyLanding);
    assert!(z(&w, 1) < 0.05, "cf1 is down");
}
