//! Faults on demand (`cfbridge sim --fault SPEC`), each flown on the paper's mission in
//! virtual time: the fault happens at its moment of the law phase and the ground station says
//! what it saw, as the summary's events and final states.

use std::process::Command;

const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");

/// `cfbridge sim` of the paper's mission with `faults`: (exit code, summary).
fn sim(faults: &[&str]) -> (Option<i32>, serde_json::Value) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_cfbridge"));
    cmd.args([
        "sim",
        PAPER,
        "--physics",
        "point-mass",
        "--no-record",
        "--json",
    ]);
    for f in faults {
        cmd.args(["--fault", f]);
    }
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let s = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"));
    (out.status.code(), s)
}

/// The events of `s` as (kind, drone).
fn events(s: &serde_json::Value) -> Vec<(String, String)> {
    s["safety_events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["kind"].as_str().unwrap().to_string(),
                e["drone"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect()
}

fn said(s: &serde_json::Value, kind: &str, drone: &str) -> bool {
    events(s).contains(&(kind.to_string(), drone.to_string()))
}

/// The law time of the first event of `kind` for `drone`, s.
fn when(s: &serde_json::Value, kind: &str, drone: &str) -> f64 {
    s["safety_events"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["kind"] == kind && e["drone"] == drone)
        .and_then(|e| e["t"].as_f64())
        .unwrap_or_else(|| panic!("no {kind} of {drone} with a time: {s}"))
}

#[test]
fn a_dropped_link_is_lost_and_the_others_land() {
    let (code, s) = sim(&["link-drop=cf2@2"]);
    assert_eq!(code, Some(4), "{s}");
    assert!(said(&s, "link_lost", "cf2"), "{s}");
    // Stale 0.25 s after the drop, lost a second after it (crazyflie-link's timeout).
    let stale = when(&s, "stale_position", "cf2");
    assert!((2.2..2.4).contains(&stale), "{stale}");
    let lost = when(&s, "link_lost", "cf2");
    assert!((2.9..3.2).contains(&lost), "{lost}");
    assert_eq!(s["final_state"]["cf2"], "lost");
    for name in ["cf1", "cf3", "cf4", "ob"] {
        assert_eq!(s["final_state"][name], "landed", "{name}: {s}");
    }
}

#[test]
fn a_stall_shorter_than_the_link_timeout_lands_that_drone_on_stale_samples() {
    let (code, s) = sim(&["stall=cf3@2+0.8"]);
    assert_eq!(code, Some(4), "{s}");
    assert!(said(&s, "stale_position", "cf3"), "{s}");
    let stale = when(&s, "stale_position", "cf3");
    assert!((2.2..2.4).contains(&stale), "{stale}");
    assert!(
        !said(&s, "link_lost", "cf3"),
        "0.8 s is within the 1 s timeout: {s}"
    );
    assert_eq!(s["final_state"]["cf3"], "landed", "{s}");
}

#[test]
fn a_sagging_battery_lands_that_drone() {
    let (code, s) = sim(&["battery-sag=cf4@1"]);
    assert_eq!(code, Some(4), "{s}");
    assert!(said(&s, "battery", "cf4"), "{s}");
    // Sagged at 1 s, below `land_battery` for 5 s.
    let low = when(&s, "battery", "cf4");
    assert!((5.9..6.3).contains(&low), "{low}");
    assert_eq!(events(&s).len(), 1, "{s}");
    assert_eq!(s["final_state"]["cf4"], "landed", "{s}");
}

#[test]
fn a_firmware_restarted_in_flight_is_found_by_its_silent_log_and_called_crashed() {
    // Its motors stop and its log blocks are gone while its radio still acknowledges: the
    // probe of its silent log (0.15 s) finds its block unknown before its samples are stale
    // (0.25 s), so no land goes to a firmware that just booted (it would arm and spin); once
    // set up again it is seen on the floor: it fell, which is said, and it is out.
    let (code, s) = sim(&["reboot=cf1@2"]);
    assert_eq!(code, Some(4), "{s}");
    let rebooted = when(&s, "rebooted", "cf1");
    assert!((2.1..2.25).contains(&rebooted), "{rebooted}");
    assert!(!said(&s, "stale_position", "cf1"), "{s}");
    assert!(said(&s, "reconnected", "cf1"), "{s}");
    assert_eq!(s["final_state"]["cf1"], "crashed", "{s}");
    for name in ["cf2", "cf3", "cf4", "ob"] {
        assert_eq!(s["final_state"][name], "landed", "{name}: {s}");
    }
}

#[test]
fn a_positioning_dropout_lands_that_drone_before_it_drifts_far() {
    // The Kalman filter on the IMU alone: its variance crosses the mission's limit about
    // 1.4 s after the fix is lost (the health log reads it at 10 Hz).
    let (code, s) = sim(&["positioning-dropout=cf2@2+3"]);
    assert_eq!(code, Some(4), "{s}");
    let t = when(&s, "position_uncertain", "cf2");
    assert!((3.3..3.7).contains(&t), "{t}");
    assert_eq!(events(&s).len(), 1, "{s}");
    for name in ["cf1", "cf2", "cf3", "cf4", "ob"] {
        assert_eq!(s["final_state"][name], "landed", "{name}: {s}");
    }
    // A short one heals before the limit: nothing to say.
    let (code, s) = sim(&["positioning-dropout=cf2@2+1"]);
    assert_eq!(code, Some(0), "{s}");
}

#[test]
fn a_short_station_stall_and_a_lossy_radio_land_nothing_early() {
    // A 0.3 s stall of the loop, 20 % of the radio's attempts lost (each retried), 3 ms
    // more on every transaction: the mission is flown to its end.
    let (code, s) = sim(&["station-stall=2+0.3", "loss=0.2", "latency=3"]);
    assert_eq!(code, Some(0), "{s}");
    assert_eq!(events(&s), [], "{s}");
    assert!(
        s["ticks"].as_u64().unwrap() < 2801,
        "ticks of the stall skipped: {s}"
    );
}

#[test]
fn a_slow_link_connects_cold_while_it_answers() {
    // 30 ms more each way from the start: every TOC entry a 60 ms round trip, so the cold
    // TOC download takes longer than the 10 s connect timeout, answering all along.
    let (code, s) = sim(&["latency=30"]);
    assert_eq!(code, Some(0), "{s}");
    assert_eq!(s["connected"], 5, "{s}");
}

#[test]
fn a_fault_after_the_flight_is_said_never_to_have_happened() {
    let out = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .args(["sim", PAPER, "--physics", "point-mass", "--no-record"])
        .args(["--fault", "reboot=cf1@200"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("1 of the --fault effects never happened"),
        "{stderr}"
    );
}

#[test]
fn a_bad_fault_is_refused_naming_it() {
    for (spec, says) in [
        ("wind=3", "unknown fault `wind`"),
        ("reboot=cf9@1", "no Crazyflie `cf9`"),
        ("stall=cf1@2", "expected T+D"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
            .args(["sim", PAPER, "--no-record", "--fault", spec])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{spec}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(says), "{spec}: {stderr}");
    }
    // The server runs no station: a station stall is refused there (at once: were it not,
    // the server would serve until killed).
    let mut child = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .args(["sim-server", PAPER, "--base-port", "0"])
        .args(["--fault", "station-stall=1+1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let begun = std::time::Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if begun.elapsed() > std::time::Duration::from_secs(20) {
            let _ = child.kill();
            panic!("sim-server took the station stall and served");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(2));
    let mut stderr = String::new();
    use std::io::Read as _;
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(stderr.contains("cfbridge sim"), "{stderr}");
}
