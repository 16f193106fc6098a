//! The whole paper mission against the simulator, end to end through the binary: five drones
//! take off, the four agents reach their spots before the line leg, pass the obstacle drone
//! and land, in virtual time, in every output mode and with both physics; and `fly` with no
//! Crazyradio fails at once, naming the radio. (How fast a dry run is belongs to the
//! benchmarks; here it runs in a debug build.)

#[path = "common/recording.rs"]
mod recording;

use std::process::Command;
use std::time::{Duration, Instant};

const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");

/// The cfbridge binary under test.
fn cfbridge() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cfbridge"))
}

/// An empty folder of this test run's own.
fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("cfbridge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `cfbridge sim` on the paper's mission and returns its JSON summary; every message
/// of its recording (each output mode has setpoints of its own) must match its schema.
fn sim(extra: &[&str]) -> serde_json::Value {
    static RUN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let record = std::env::temp_dir().join(format!(
        "cfbridge-sim-{}-{}.mcap",
        std::process::id(),
        RUN.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
    ));
    let out = cfbridge()
        .args(["sim", PAPER, "--json", "--record"])
        .arg(&record)
        // A cache of its own: a warm one (another test's) connects sooner in virtual time,
        // shifting the whole flight, and which test warms it first is up to the scheduler.
        .arg("--toc-cache")
        .arg(record.with_extension("toc"))
        .args(extra)
        .output()
        .expect("run cfbridge sim");
    assert!(
        out.status.success(),
        "cfbridge sim {extra:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A clean flight warns of nothing (the default log level is warn): in particular every
    // link still answers the ping before it is closed.
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("WARN"),
        "cfbridge sim {extra:?} warned:\n{stderr}"
    );
    recording::assert_messages_match_their_schemas(&std::fs::read(&record).unwrap());
    let _ = std::fs::remove_file(&record);
    let _ = std::fs::remove_dir_all(record.with_extension("toc"));
    serde_json::from_slice(&out.stdout).expect("a JSON summary")
}

fn check(extra: &[&str]) {
    let s = sim(extra);
    let f = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{k} in {s}"));
    assert_eq!(s["connected"], 5, "{s}");
    assert_eq!(s["ticks"], 2801);
    assert!(
        f("error_before_first_move_m") < 0.1,
        "{extra:?}: an agent is {} m from its spot before the line leg",
        f("error_before_first_move_m")
    );
    assert!(f("final_formation_error_m") < 0.1, "{extra:?}: {s}");
    assert!(f("min_obstacle_distance_m") > 0.15, "{extra:?}: {s}");
    assert!(f("min_pair_distance_m") > 0.0, "{extra:?}: {s}");
    assert!(
        s["formation_time_s"].as_f64().is_some(),
        "{extra:?}: never in formation"
    );
    assert!(f("lowest_battery_v") > 3.5);
}

#[test]
fn paper_mission_full_state_quadrotor() {
    check(&[]);
}

#[test]
fn paper_mission_point_mass() {
    check(&["--physics", "point-mass"]);
}

#[test]
fn paper_mission_velocity_mode() {
    check(&["--mode", "velocity"]);
}

#[test]
fn paper_mission_attitude_mode() {
    check(&["--mode", "attitude"]);
}

#[test]
fn same_seed_same_flight() {
    assert_eq!(sim(&["--seed", "3"]), sim(&["--seed", "3"]));
}

#[test]
fn fly_without_a_crazyradio_fails_fast_naming_it() {
    let started = Instant::now();
    let out = cfbridge()
        .args(["fly", PAPER, "--no-record"])
        .output()
        .expect("run cfbridge fly");
    // Not a speed test: a guard that it fails instead of hanging (it takes milliseconds).
    assert!(started.elapsed() < Duration::from_secs(10));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("error: radio://0/80/2M/E7E7E7E701: no Crazyradio"),
        "{stderr}"
    );
}

/// The paper's mission with agents added on its dongle (`radio://0`) up to `n` Crazyflies.
fn crowded(n: usize) -> String {
    let mut text = std::fs::read_to_string(PAPER).unwrap();
    for k in 6..n + 1 {
        text.push_str(&format!(
            "\n[[drone]]\nname = \"x{k}\"\nuri = \"radio://0/80/2M/E7E7E7E7{k:02X}\"\ninitial_position = [{}, 1.6, 0.0]\noffset = [{}, 1.0, 0.0]\n",
            k as f64 * 0.3 - 3.0,
            k as f64 * 0.3 - 3.0
        ));
    }
    text
}

#[test]
fn an_overloaded_dongle_is_refused_with_its_numbers_and_seen_in_flight_when_forced() {
    // Fourteen Crazyflies on one Crazyradio 2.0 at 100 Hz: 14 x 110 = 1540 transactions/s
    // needed (each link's 100 Hz estimate and 10 Hz health logs down), 1000 made, 800 of
    // them to plan on.
    let text = crowded(14);
    let dir = scratch("budget");
    let path = dir.join("crowded.toml");
    std::fs::write(&path, text).unwrap();
    let out = cfbridge()
        .args(["check", "--json"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let load = &doc["radio_load"][0];
    assert_eq!(load["dongle"], "radio://0");
    assert_eq!(load["kind"], "2.0");
    assert_eq!(load["drones"], 14);
    assert_eq!(load["transactions_per_s"], 1540.0);
    let capacity = load["capacity_per_s"].as_f64().unwrap();
    assert!((capacity - 1000.0).abs() < 1e-6, "{load}");
    // `sim` refuses it with the numbers.
    let out = cfbridge()
        .arg("sim")
        .arg(&path)
        .arg("--no-record")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("radio radio://0: load within capacity: 14 Crazyflies on a Crazyradio 2.0 need 1540 transactions/s of the 800 it may plan on (80 % of its 1000)"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_dongle_just_over_its_load_is_seen_in_flight_as_late_samples() {
    // Ten Crazyflies on one Crazyradio 2.0: each link's turn comes 100 times a second for 110
    // log packets, so the firmware's transmit queue grows and the samples arrive later and
    // later until the stale-position rule lands them: late samples, not silence.
    let text = crowded(10);
    let dir = scratch("late");
    let path = dir.join("crowded.toml");
    std::fs::write(&path, &text).unwrap();
    let out = cfbridge()
        .arg("sim")
        .arg(&path)
        .args(["--no-record", "--force", "--json"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).expect(&stderr);
    assert_ne!(out.status.code(), Some(0), "{s}");
    let events = s["safety_events"].as_array().unwrap();
    let stale = events
        .iter()
        .filter(|e| e["kind"] == "stale_position")
        .count();
    assert!(stale >= 1, "{s}");
    assert!(
        events.iter().all(|e| e["kind"] != "link_lost"),
        "late, not lost: {s}"
    );
    for (name, state) in s["final_state"].as_object().unwrap() {
        assert_eq!(state, "landed", "{name}: {s}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn scan_without_a_dongle_says_so_and_exits_1() {
    let out = cfbridge().arg("scan").output().unwrap();
    if std::path::Path::new("/dev/bus/usb").exists() && out.status.success() {
        return; // a machine with a dongle
    }
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no Crazyradio found"));
}

/// The messages of a recording: (topic, data), in order.
fn messages(path: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.data.into_owned())
        })
        .collect()
}

#[test]
fn every_flight_is_recorded_and_the_same_seed_records_the_same_file() {
    let dir = scratch("rec-test");
    let run = |name: &str| {
        let path = dir.join(name);
        let out = cfbridge()
            .args(["sim", PAPER, "--seed", "1", "--record"])
            .arg(&path)
            // As a user runs it, twice in one folder: `sim` keeps no TOC cache unless told
            // to (a warm one would connect sooner and shift the flight).
            .current_dir(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        messages(&path)
    };
    let a = run("a.mcap");
    let count = |t: &str| a.iter().filter(|(topic, _)| topic == t).count();
    assert_eq!(count("/mission"), 1);
    assert_eq!(count("/law/tick"), 2801);
    assert!(count("/health") > 250);
    let phases: Vec<String> = a
        .iter()
        .filter(|(t, _)| t == "/phase")
        .map(|(_, d)| String::from_utf8_lossy(d).into_owned())
        .collect();
    assert_eq!(phases.len(), 4, "{phases:?}");
    let mission: serde_json::Value = serde_json::from_slice(&a[0].1).unwrap();
    assert_eq!(mission["text"], std::fs::read_to_string(PAPER).unwrap());

    // Every tick carries the setpoint that went on the air (full-state by default).
    let tick: serde_json::Value =
        serde_json::from_slice(&a.iter().find(|(t, _)| t == "/law/tick").unwrap().1).unwrap();
    let sp = &tick["drones"][0]["setpoint"];
    assert_eq!(sp["type"], "full_state", "{tick}");
    assert_eq!(sp["a"].as_array().map(Vec::len), Some(3));
    for (k, u) in tick["drones"][0]["u"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        // The acceleration sent is u, rounded to crazyflie-lib's f32 (recorded as the
        // shortest decimal that reads back as that f32).
        assert_eq!(
            sp["a"][k].as_f64().unwrap() as f32,
            u.as_f64().unwrap() as f32
        );
    }

    // Every position sample of all five Crazyflies, at 100 Hz, with both clocks.
    let positions: Vec<serde_json::Value> = a
        .iter()
        .filter(|(t, _)| t == "/position")
        .map(|(_, d)| serde_json::from_slice(d).unwrap())
        .collect();
    for name in ["cf1", "cf2", "cf3", "cf4", "ob"] {
        let mine: Vec<&serde_json::Value> =
            positions.iter().filter(|p| p["name"] == name).collect();
        // 28 s of law phase alone is 2800 samples.
        assert!(mine.len() > 2800, "{name}: {} samples", mine.len());
        let fw: Vec<u64> = mine
            .iter()
            .map(|p| p["firmware_ms"].as_u64().unwrap())
            .collect();
        assert!(
            fw.windows(2).all(|w| w[1] == w[0] + 10),
            "{name}: 10 ms apart on board"
        );
        let rx: Vec<f64> = mine
            .iter()
            .map(|p| p["received_s"].as_f64().unwrap())
            .collect();
        assert!(
            rx.windows(2).all(|w| w[1] >= w[0]),
            "{name}: received in order"
        );
    }

    // Every message is valid against the JSON schema its channel declares.
    let topics =
        recording::assert_messages_match_their_schemas(&std::fs::read(dir.join("a.mcap")).unwrap());
    assert_eq!(
        topics,
        [
            "/health",
            "/law/tick",
            "/link",
            "/mission",
            "/phase",
            "/position",
            "/scene"
        ]
    );

    // Foxglove's 3D panel: /scene is a foxglove.SceneUpdate with every drone in it.
    let bytes = std::fs::read(dir.join("a.mcap")).unwrap();
    let scene = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .find(|m| m.channel.topic == "/scene")
        .expect("a /scene message");
    let schema = scene.channel.schema.as_ref().unwrap();
    assert_eq!(schema.name, "foxglove.SceneUpdate");
    assert_eq!(schema.encoding, "jsonschema");
    assert_eq!(scene.channel.message_encoding, "json");
    let update: serde_json::Value = serde_json::from_slice(&scene.data).unwrap();
    let ids: Vec<&str> = update["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["cf1", "cf2", "cf3", "cf4", "ob"]);
    assert_eq!(count("/scene"), 281, "10 Hz over 2801 ticks");

    // Radio statistics per Crazyflie at 10 Hz: in the middle of the flight an agent gets
    // its 100 setpoints a second and sends back 100 estimates and 10 health records.
    let links: Vec<serde_json::Value> = a
        .iter()
        .filter(|(t, _)| t == "/link")
        .map(|(_, d)| serde_json::from_slice(d).unwrap())
        .collect();
    // Every 10 ticks from take-off to the end: more than the law phase's 281.
    assert!(links.len() > 281, "{}", links.len());
    let mid = &links[links.len() / 2]["crazyflies"][0];
    assert_eq!(mid["name"], "cf1");
    let rate = |k: &str| mid[k].as_f64().unwrap();
    assert!((rate("uplink_rate") - 100.0).abs() < 5.0, "{mid}");
    assert!((rate("downlink_rate") - 110.0).abs() < 5.0, "{mid}");
    assert!(rate("link_quality") > 0.9, "{mid}");

    let b = run("b.mcap");
    let ticks = |m: &[(String, Vec<u8>)]| {
        m.iter()
            .filter(|(t, _)| t == "/law/tick")
            .map(|(_, d)| d.clone())
            .collect::<Vec<_>>()
    };
    assert!(
        ticks(&a) == ticks(&b),
        "the same seed gives the same command stream"
    );
    // And the same file, byte for byte: in virtual time the chunk boundaries follow the
    // recording's clock, not the machine's load.
    assert!(
        std::fs::read(dir.join("a.mcap")).unwrap() == std::fs::read(dir.join("b.mcap")).unwrap(),
        "the same seed records the same file"
    );
    assert!(!dir.join("cache").exists(), "sim wrote a TOC cache");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn replay_is_bit_exact_recovers_cut_files_and_finds_a_changed_command() {
    let dir = scratch("replay-test");
    let path = dir.join("flight.mcap");
    let out = cfbridge()
        .args(["sim", PAPER, "--mode", "velocity", "--record"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let replay = |p: &std::path::Path| cfbridge().arg("replay").arg(p).output().unwrap();
    let r = replay(&path);
    assert_eq!(
        r.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(
        String::from_utf8_lossy(&r.stdout).contains("replayed 2801 ticks: every command bit-exact")
    );

    // One CSV per topic.
    let csv = dir.join("csv");
    let out = cfbridge()
        .arg("export")
        .arg(&path)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(out.status.success());
    let ticks = std::fs::read_to_string(csv.join("law_tick.csv")).unwrap();
    assert_eq!(ticks.lines().count(), 2802, "a header and a row per tick");
    assert!(ticks.lines().next().unwrap().contains("drones.2.u_f.0"));

    // Cut in the middle, as a SIGKILL would leave it.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let r = replay(&cut);
    assert_eq!(
        r.status.code(),
        Some(3),
        "what it verified is less than the file"
    );
    assert!(String::from_utf8_lossy(&r.stderr).contains("ends early"));

    // One command changed: the replay names it.
    let rec = cfbridge::replay::read(&path).unwrap();
    let changed = dir.join("changed.mcap");
    let mut w =
        cfbridge::record::Recorder::create(&changed, cfbridge::record::Flush::LogTime).unwrap();
    let mut seen = 0;
    for (k, (topic, data)) in rec.messages.iter().enumerate() {
        let mut v: serde_json::Value = serde_json::from_slice(data).unwrap();
        if topic == "/law/tick" {
            seen += 1;
            if seen == 100 {
                v["drones"][2]["u_f"][0] = serde_json::json!(1.0);
            }
        }
        let topic: &'static str = Box::leak(topic.clone().into_boxed_str());
        w.write(topic, k as u64, &v).unwrap();
    }
    w.finish().unwrap();
    let r = replay(&changed);
    assert_eq!(r.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(
        stdout.contains("first difference at tick 99") && stdout.contains("cf3 u_f"),
        "{stdout}"
    );

    // Not a recording at all.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not mcap").unwrap();
    let r = replay(&junk);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("not a cfbridge recording"));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_recording_killed_mid_flight_still_replays() {
    let dir = scratch("kill-test");
    let path = dir.join("killed.mcap");
    let mut child = cfbridge()
        .args(["sim", PAPER, "--realtime", "--record"])
        .arg(&path)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Take-off ends about 8 s after the start (a cold connect: the stock firmware's TOCs,
    // about 900 entries, about 3 s; the pre-flight checks; the 2.5 s take-off): kill it a few
    // seconds into the law phase.
    std::thread::sleep(Duration::from_secs(13));
    child.kill().unwrap(); // SIGKILL
    let _ = child.wait();
    let out = cfbridge().arg("replay").arg(&path).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(3),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("ends early"));
    let ticks: usize = stdout
        .split_whitespace()
        .nth(1)
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(ticks > 50, "recovered {ticks} ticks: {stdout}");

    // And reports it: the numbers and figures of what was recovered, saying how much.
    let out = cfbridge()
        .arg("report")
        .arg(&path)
        .arg("--json")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(3),
        "less than a whole flight: {stderr}"
    );
    assert!(
        stderr.contains("ends early") && stderr.contains(&format!("{ticks} law ticks")),
        "{stderr}"
    );
    let rep: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(!rep["truncated"].is_null());
    // The law time the recovered ticks cover: 10 ms a tick, more where a loaded machine made
    // the real-time loop skip ticks (never fewer).
    let duration = rep["duration_s"].as_f64().unwrap();
    let spanned = (ticks - 1) as f64 * 0.01;
    assert!(
        duration >= spanned - 1e-6 && duration < spanned + 1.0,
        "{duration} s for {ticks} ticks"
    );
    assert_eq!(rep["figures"].as_array().map(Vec::len), Some(12), "{rep}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn report_reads_back_the_numbers_the_flight_printed() {
    let dir = scratch("report-test");
    let path = dir.join("flight.mcap");
    let out = cfbridge()
        .args(["sim", PAPER, "--json", "--record"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let live: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let report = |p: &std::path::Path| {
        cfbridge()
            .arg("report")
            .arg(p)
            .arg("--json")
            .output()
            .unwrap()
    };
    let r = report(&path);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    for k in [
        "min_pair_distance_m",
        "min_obstacle_distance_m",
        "formation_time_s",
        "error_before_first_move_m",
        "final_formation_error_m",
        "max_speed_mps",
        "pairs_below_collision_distance",
    ] {
        let (a, b) = (live[k].as_f64().unwrap(), rep[k].as_f64().unwrap());
        assert!(
            (a - b).abs() < 1e-9,
            "{k}: flight said {a}, report says {b}"
        );
    }
    assert_eq!(live["min_pair"], rep["min_pair"]);
    assert_eq!(
        rep["drones"],
        serde_json::json!(["cf1", "cf2", "cf3", "cf4"])
    );
    assert!(
        (rep["duration_s"].as_f64().unwrap() - 28.0).abs() < 1e-6,
        "{rep}"
    );
    // The separation filter keeps every pair apart (the paper's law alone lets two agents pass
    // 4 cm apart).
    assert_eq!(rep["pairs_below_collision_distance"], 0, "{rep}");
    assert_eq!(rep["separation"]["mode"], "centralised", "{rep}");
    assert!(
        rep["separation"]["ticks_changed"].as_u64().unwrap() > 0,
        "{rep}"
    );
    assert_eq!(live["separation"], rep["separation"]);
    assert!(rep["truncated"].is_null());

    // The figures, beside the recording, in PNG and SVG.
    let figures = dir.join("flight-report");
    for stem in [
        "pair_distances",
        "obstacle_distances",
        "snapshots",
        "formation_error",
        "commanded_acceleration",
        "filter_intervention",
    ] {
        let png = figures.join(format!("{stem}.png"));
        let img = image::open(&png)
            .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
            .to_rgb8();
        assert_eq!(img.dimensions(), (1200, 720), "{stem}");
        // Drawn on: curves in colour, not a blank canvas.
        let coloured = img
            .pixels()
            .filter(|p| {
                let [r, g, b] = p.0;
                r.max(g).max(b) - r.min(g).min(b) > 60
            })
            .count();
        assert!(coloured > 2000, "{stem}: {coloured} coloured pixels");
        let svg = std::fs::read_to_string(figures.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{stem}");
        let wants: &[&str] = match stem {
            "pair_distances" => &[
                "law time (s)",
                "distance (m)",
                "d_r = 0.40 m",
                "d_c = 0.70 m",
                "cf2 - cf4",
            ],
            "obstacle_distances" => &["law time (s)", "d_r = 0.40 m", "cf1 - ob"],
            "snapshots" => &["x (m)", "y (m)", "t = 0.00 s", "t = 28.00 s", "cf3", "ob"],
            "formation_error" => &["error (m)", "tolerance 0.05 m", "in formation at"],
            "filter_intervention" => &["|u_filter - u_law| (m/s^2)", "cf1", "cf4"],
            _ => &["acceleration (m/s^2)", "cf1", "cf4"],
        };
        for w in wants {
            assert!(svg.contains(w), "{stem}.svg has no {w:?}");
        }
    }
    let listed: Vec<&str> = rep["figures"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| f.as_str())
        .collect();
    assert_eq!(listed.len(), 12, "{listed:?}");

    // Snapshot times outside the flight are refused, naming the time.
    let r = cfbridge()
        .arg("report")
        .arg(&path)
        .args(["--at", "5,99"])
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("snapshot time 99 s is outside"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );

    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not mcap").unwrap();
    let r = report(&junk);
    assert!(!r.status.success());
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("not a cfbridge recording"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bench_replay_records_replays_and_reports_a_flight() {
    // Only that it runs end to end and is consistent; the speeds belong to the benchmark.
    let out = cfbridge()
        .args([
            "bench", "replay", "--json", "--drones", "3", "--hold-s", "1",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["drones"], 3);
    let f = |k: &str| r[k].as_f64().unwrap();
    assert!(f("flight_s") > 0.9, "{r}");
    assert!(f("replay_s") > 0.0 && f("report_s") > 0.0 && f("report_with_figures_s") > 0.0);
    assert!(
        (f("replay_speedup") - f("flight_s") / f("replay_s")).abs() < 1e-6 * f("replay_speedup")
    );
}

#[test]
fn replay_set_changes_the_law_and_reports_how_the_metrics_change() {
    let dir = scratch("set-test");
    let path = dir.join("flight.mcap");
    let out = cfbridge()
        .args(["sim", PAPER, "--seed", "1", "--toc-cache"])
        .arg(dir.join("cache"))
        .arg("--record")
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let set = |sets: &[&str]| {
        let mut c = cfbridge();
        c.arg("replay").arg(&path).arg("--json");
        for s in sets {
            c.args(["--set", s]);
        }
        c.output().unwrap()
    };
    let json = |o: &std::process::Output| -> serde_json::Value {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };

    // The recorded value: nothing changes, and both re-flights are the same flight.
    let same = json(&set(&["law.mu=0.5"]));
    assert_eq!(same["commands"]["ticks"], 2801, "{same}");
    assert_eq!(same["commands"]["ticks_changed"], 0, "{same}");
    assert_eq!(same["law_changed"], false, "{same}");
    assert_eq!(same["reflown"], same["reflown_with_set"]);

    // The paper's law alone: the commands change where the filter acted, and the re-flight's
    // closest pair comes far closer than the filtered one.
    let off = json(&set(&["separation.mode=off"]));
    assert_eq!(off["law_changed"], true, "{off}");
    assert!(
        off["commands"]["ticks_changed"].as_u64().unwrap() > 0,
        "{off}"
    );
    let d = |r: &serde_json::Value, k: &str| r[k]["min_pair_distance_m"].as_f64().unwrap();
    assert!(d(&off, "reflown") > 0.23, "{off}");
    assert!(d(&off, "reflown_with_set") < 0.15, "{off}");
    // A larger separation: the re-flight keeps it.
    let wide = json(&set(&["separation.min_distance=0.35"]));
    assert!(d(&wide, "reflown_with_set") > 0.33, "{wide}");

    // A stronger potential with the law alone: the closest pair of the re-flight moves apart.
    let r = json(&set(&["separation.mode=off"]));
    let r_mu = json(&set(&["separation.mode=off", "law.mu=1.0"]));
    let mu_gain = d(&r_mu, "reflown_with_set") - d(&r, "reflown_with_set");
    assert!(
        mu_gain > 0.005,
        "mu = 1.0 without the filter gains only {mu_gain} m"
    );
    let r = json(&set(&["law.mu=1.0"]));
    assert_eq!(r["law_changed"], true, "{r}");
    assert!(r["commands"]["ticks_changed"].as_u64().unwrap() > 0, "{r}");
    // (Small: the filter decides the command near the crossing, where mu acts.)
    assert!(
        r["commands"]["max_change_mps2"].as_f64().unwrap() > 0.0,
        "{r}"
    );
    // With the filter on, the closest pair of both re-flights is the filter's.
    assert!(d(&r, "reflown_with_set") > 0.23, "{r}");
    // The recorded metrics are the report's.
    let rep = cfbridge()
        .arg("report")
        .arg(&path)
        .args(["--json", "--no-figures"])
        .output()
        .unwrap();
    let rep: serde_json::Value = serde_json::from_slice(&rep.stdout).unwrap();
    assert_eq!(r["recorded"]["min_pair"], rep["min_pair"]);

    // The text form names the change and the three columns.
    let text = cfbridge()
        .arg("replay")
        .arg(&path)
        .args(["--set", "law.mu=1.0"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("with law.mu=1.0") && text.contains("smallest pair distance"),
        "{text}"
    );

    // Keys the mission does not have, and values it refuses, are named.
    for (s, says) in [
        ("law.muu=1", "`law.muu`: unknown key `muu`"),
        ("law.mu=-1", "`law.mu`: mu must be a positive number"),
        ("drone[7].name=x", "`drone[7]`: the mission has 4 of them"),
        ("law.mu", "expected KEY=VALUE"),
    ] {
        let o = set(&[s]);
        assert_eq!(o.status.code(), Some(2), "{s}");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains(says), "--set {s}: {stderr}");
    }
    let _ = std::fs::remove_dir_all(dir);
}
