//! The operator's signals end a flight by landing it, whatever sends them (`kill`, `timeout`,
//! `docker stop`, a dropped ssh session): a real-time simulated flight of the paper's mission
//! gets SIGTERM in the air, lands every drone and exits with the operator-abort status.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");

#[cfg(unix)]
#[test]
fn sigterm_lands_every_drone_and_exits_3() {
    let child = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .args(["sim", PAPER, "--realtime", "--json", "--no-record"])
        .args(["--physics", "point-mass", "--seed", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A cold connect takes about 2.5 s here (the stock firmware's TOCs, once, then warm for
    // the rest), the pre-flight checks about 3 s and the take-off 2.5 s: at 11 s the swarm
    // flies the law.
    let start = Instant::now();
    std::thread::sleep(Duration::from_secs(11));
    let sent = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("SIGTERM: landing every drone"), "{stderr}");
    // The mission is 33 s long: the signal ended it.
    assert!(start.elapsed() < Duration::from_secs(25));
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["outcome"], "operator_abort", "{s}");
    let kinds: Vec<&str> = s["safety_events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert!(kinds.contains(&"operator_land"), "{s}");
    let finals = s["final_state"].as_object().unwrap();
    assert_eq!(finals.len(), 5, "{s}");
    for (name, state) in finals {
        assert_eq!(state, "landed", "{name}: {s}");
    }
}
