//! Faults over `udp://` against `cfbridge sim-server` in another process, in real time: the
//! whole server killed mid-flight, and the server stalled (SIGSTOP, SIGCONT) for 6 s and for
//! 1.4 s. UDP has no acknowledgement: a link is dead when its peer stays silent for a second
//! while the station sends. Killed or stalled for longer than the reconnect window, each
//! flight ends within seconds of the fault, every drone's link reported lost (the obstacle
//! drone's too), exit 4; stalled for 1.4 s, every link is connected again before the
//! firmware's 2 s watchdog and every drone lands. The station itself stalled for 0.3 s: the
//! late tick is skipped, the samples read meanwhile are fresh, nothing lands early. And a
//! grounded obstacle drone's server killed: its link, which carries only pings, is found dead.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

mod common;

const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");

/// One fault flight at a time: each is two real-time processes of the debug build, and a
/// reconnection's score of round trips must not starve behind another flight on 2 cores.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn alone() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

/// The paper mission with each Crazyflie at its endpoint of `server`.
fn mission(server: &common::SimServer, tag: &str) -> (PathBuf, PathBuf) {
    let mut text = std::fs::read_to_string(PAPER).unwrap();
    for (k, uri) in server.uris.iter().enumerate() {
        let radio = format!("uri = \"radio://0/80/2M/E7E7E7E70{}\"", k + 1);
        assert_eq!(text.matches(&radio).count(), 1, "{radio}");
        text = text.replace(&radio, &format!("uri = \"{uri}\""));
    }
    let dir = std::env::temp_dir().join(format!("cfbridge-udpf-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("paper-udp.toml");
    std::fs::write(&path, text).unwrap();
    (path, dir)
}

/// `cfbridge fly` of `mission`, its stderr read until the law phase begins.
fn fly_until_the_law_phase(mission: &Path, dir: &Path) -> (Child, std::thread::JoinHandle<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .arg("fly")
        .arg(mission)
        .args(["--json", "--no-record", "--toc-cache"])
        .arg(dir.join("toc"))
        .env("CFBRIDGE_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run cfbridge fly");
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut seen = String::new();
    loop {
        let line = lines
            .next()
            .expect("the flight reaches the law phase")
            .unwrap();
        seen.push_str(&line);
        seen.push('\n');
        if line.contains("phase: Law") {
            break;
        }
    }
    // The rest of stderr, for the failure messages.
    let rest = std::thread::spawn(move || {
        for line in lines.map_while(Result::ok) {
            seen.push_str(&line);
            seen.push('\n');
        }
        seen
    });
    (child, rest)
}

/// The flight's exit status and summary.
fn finish(
    child: Child,
    stderr: std::thread::JoinHandle<String>,
) -> (Option<i32>, serde_json::Value, String) {
    let out = child.wait_with_output().unwrap();
    let stderr = stderr.join().unwrap();
    let s = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("a summary ({e}):\n{stderr}"));
    (out.status.code(), s, stderr)
}

/// Stops process `pid` for `d` (SIGSTOP, then SIGCONT).
fn stop_for(pid: u32, d: Duration) {
    let signal = |sig: &str| {
        let ok = Command::new("kill")
            .args([sig, &pid.to_string()])
            .status()
            .unwrap();
        assert!(ok.success(), "kill {sig} {pid}");
    };
    signal("-STOP");
    std::thread::sleep(d);
    signal("-CONT");
}

fn assert_every_link_lost(code: Option<i32>, s: &serde_json::Value, stderr: &str) {
    assert_eq!(code, Some(4), "{s}\n{stderr}");
    for name in ["cf1", "cf2", "cf3", "cf4", "ob"] {
        assert_eq!(s["final_state"][name], "lost", "{name}: {s}");
        assert!(
            s["safety_events"]
                .as_array()
                .unwrap()
                .iter()
                .any(|e| e["kind"] == "link_lost" && e["drone"] == name),
            "{name}'s link loss is said: {s}"
        );
    }
    assert!(s["ticks"].as_u64().unwrap() < 2801, "ended early: {s}");
}

/// The paper mission flown over `udp://` against a sim-server, `fault` done to the server
/// (it may end it) or the station 2 s into the law phase: the exit status, summary, stderr.
fn fly_through(
    tag: &str,
    fault: impl FnOnce(common::SimServer, &Child) -> Option<common::SimServer>,
) -> (Option<i32>, serde_json::Value, String) {
    let _alone = alone();
    let server = common::SimServer::start(PAPER);
    let (path, dir) = mission(&server, tag);
    let (child, stderr) = fly_until_the_law_phase(&path, &dir);
    std::thread::sleep(Duration::from_secs(2));
    let server = fault(server, &child);
    let out = finish(child, stderr);
    drop(server);
    let _ = std::fs::remove_dir_all(dir);
    out
}

#[test]
fn killing_the_sim_server_mid_flight_loses_every_link_and_says_so() {
    let (code, s, stderr) = fly_through("kill", |server, _| {
        drop(server); // SIGKILL
        None
    });
    assert_every_link_lost(code, &s, &stderr);
}

#[test]
fn a_six_second_stall_of_the_sim_server_loses_every_link_and_says_so() {
    // Longer than the reconnect window (3 s from the link declared dead, 1 s in).
    let (code, s, stderr) = fly_through("stall", |server, _| {
        stop_for(server.pid(), Duration::from_secs(6));
        Some(server)
    });
    assert_every_link_lost(code, &s, &stderr);
}

#[test]
fn a_short_stall_of_the_sim_server_is_reconnected_and_every_drone_lands() {
    let (code, s, stderr) = fly_through("short-stall", |server, _| {
        stop_for(server.pid(), Duration::from_millis(1400));
        Some(server)
    });
    assert_eq!(code, Some(4), "{s}\n{stderr}");
    let said = |kind: &str, name: &str| {
        s["safety_events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == kind && e["drone"] == name)
    };
    for name in ["cf1", "cf2", "cf3", "cf4", "ob"] {
        assert!(said("link_lost", name), "{name}: {s}\n{stderr}");
        assert!(said("reconnected", name), "{name}: {s}\n{stderr}");
        assert_eq!(s["final_state"][name], "landed", "{name}: {s}\n{stderr}");
    }
}

#[test]
fn a_short_stall_of_the_station_lands_nothing() {
    // The station itself stops for 0.3 s (a loaded laptop): the datagrams that came
    // meanwhile wait in its sockets. Its links are alive and its samples fresh once read:
    // the mission goes on.
    let (code, s, stderr) = fly_through("station-stall", |server, station| {
        stop_for(station.id(), Duration::from_millis(300));
        Some(server)
    });
    assert_eq!(s["safety_events"], serde_json::json!([]), "{stderr}");
    assert_eq!(code, Some(0), "{s}\n{stderr}");
    // The ticks of the stall were skipped, not made up for; the law phase went on to its end.
    let ticks = s["ticks"].as_u64().unwrap();
    assert!(ticks > 2700 && ticks <= 2801, "{ticks}");
    for name in ["cf1", "cf2", "cf3", "cf4", "ob"] {
        assert_eq!(s["final_state"][name], "landed", "{name}: {s}");
    }
}

#[test]
fn a_grounded_obstacle_drones_lost_link_is_said() {
    let _alone = alone();
    // The obstacle drone stays on the ground (`fly = false`) at an endpoint of a second
    // sim-server, killed 2 s into the law phase: nothing is sent to it but pings, and its
    // link is found dead all the same. The agents fly on.
    let agents = common::SimServer::start(PAPER);
    let other = common::SimServer::start(PAPER);
    let mut text = std::fs::read_to_string(PAPER).unwrap();
    for (k, uri) in agents.uris.iter().enumerate().take(4) {
        let radio = format!("uri = \"radio://0/80/2M/E7E7E7E70{}\"", k + 1);
        text = text.replace(&radio, &format!("uri = \"{uri}\""));
    }
    text = text.replace(
        "uri = \"radio://0/80/2M/E7E7E7E705\"",
        &format!("uri = \"{}\"\nfly = false", other.uris[4]),
    );
    let dir = std::env::temp_dir().join(format!("cfbridge-udpf-{}-ground", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("paper-udp.toml");
    std::fs::write(&path, text).unwrap();
    let (child, stderr) = fly_until_the_law_phase(&path, &dir);
    std::thread::sleep(Duration::from_secs(2));
    drop(other);
    let (code, s, stderr) = finish(child, stderr);
    assert_eq!(code, Some(4), "{s}\n{stderr}");
    assert_eq!(s["final_state"]["ob"], "lost", "{s}");
    assert!(
        s["safety_events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "link_lost" && e["drone"] == "ob"),
        "{s}"
    );
    for name in ["cf1", "cf2", "cf3", "cf4"] {
        assert_eq!(s["final_state"][name], "landed", "{name}: {s}");
    }
    drop(agents);
    let _ = std::fs::remove_dir_all(dir);
}
