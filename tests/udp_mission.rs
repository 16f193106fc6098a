//! A ground station in one process flies the paper mission against `cfbridge sim-server` in
//! another, over `udp://`, in real time (about 40 s).

use std::process::Command;

mod common;

#[test]
fn paper_mission_over_udp_against_sim_server() {
    let paper = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");
    let server = common::SimServer::start(paper);
    let uris = &server.uris;
    // The same mission, each Crazyflie at its UDP endpoint (same order: agents, obstacle).
    let mut text = std::fs::read_to_string(paper).unwrap();
    for (k, uri) in uris.iter().enumerate() {
        let radio = format!("uri = \"radio://0/80/2M/E7E7E7E70{}\"", k + 1);
        assert_eq!(text.matches(&radio).count(), 1, "{radio}");
        text = text.replace(&radio, &format!("uri = \"{uri}\""));
    }
    let dir = std::env::temp_dir().join(format!("cfbridge-udp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mission = dir.join("paper-udp.toml");
    std::fs::write(&mission, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .arg("fly")
        .arg(&mission)
        .args(["--json", "--no-record", "--toc-cache"])
        .arg(dir.join("toc"))
        .output()
        .expect("run cfbridge fly");
    assert!(
        out.status.success(),
        "fly over udp failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["connected"], 5);
    assert!(
        s["error_before_first_move_m"].as_f64().unwrap() < 0.1,
        "{s}"
    );
    assert!(s["min_obstacle_distance_m"].as_f64().unwrap() > 0.15, "{s}");
    let _ = std::fs::remove_dir_all(dir);
}
