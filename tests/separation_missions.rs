//! The separation filter end to end, through the binary against the simulator in virtual
//! time: the paper's mission keeps every pair and the obstacle min_distance apart (less 2 cm)
//! in every output mode, with both physics and both forms of the filter, and reaches the
//! formation no later than 15 % (centralised) or 25 % (decentralised) after the paper's law
//! alone; the antipodal swaps of 10 and of 50 agents reach every spot in both forms of the
//! filter, with both physics.

use std::path::{Path, PathBuf};
use std::process::Command;

const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cfbridge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `mission` with its `[separation]` mode line replaced, written into `dir`.
fn with_mode(mission: &str, mode: &str, dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(Path::new(CONFIG).join(mission)).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("mode = "))
        .expect("a [separation] mode line");
    let path = dir.join(format!("{mode}-{mission}"));
    std::fs::write(&path, text.replacen(line, &format!("mode = \"{mode}\""), 1)).unwrap();
    path
}

/// The JSON summary of `cfbridge sim mission --seed 1` with `extra` arguments.
/// (No TOC cache: a warm cache changes when the flight starts, and so the flight.)
fn sim(mission: &Path, extra: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .arg("sim")
        .arg(mission)
        .args(["--seed", "1", "--json", "--no-record"])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}: {}",
        mission.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn num(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"))
}

#[test]
fn the_paper_mission_keeps_min_distance_in_every_mode_physics_and_form() {
    let dir = scratch("separation-paper");
    let off = with_mode("paper.toml", "off", &dir);
    let forms = [
        (Path::new(CONFIG).join("paper.toml"), "centralised", 1.15),
        (
            with_mode("paper.toml", "decentralised", &dir),
            "decentralised",
            1.25,
        ),
    ];
    for physics in ["quadrotor", "point-mass"] {
        for mode in ["full-state", "velocity", "attitude"] {
            let args = ["--physics", physics, "--mode", mode];
            let b = sim(&off, &args);
            for (on, form, slower) in &forms {
                let a = sim(on, &args);
                let d = num(&a["separation"], "min_distance");
                let what = format!("{physics}, {mode}, {form}: filtered {a}\nlaw alone {b}");
                assert_eq!(a["separation"]["mode"], *form);
                assert!(num(&a, "min_pair_distance_m") >= d - 0.02, "{what}");
                assert!(num(&a, "min_obstacle_distance_m") >= d - 0.02, "{what}");
                let (ta, tb) = (num(&a, "formation_time_s"), num(&b, "formation_time_s"));
                assert!(
                    ta <= slower * tb,
                    "{what}: formation at {ta} s, {tb} s without the filter"
                );
            }
            // The law alone lets two agents touch: the filter is what keeps them apart.
            assert!(
                num(&b, "min_pair_distance_m") < 0.1,
                "{physics}, {mode}: {b}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// `swap` (a mission in config/) flown in both forms of the filter with `physics`: every
/// agent at its spot, every pair min_distance apart less 2 cm, no safety event.
fn swap_in_both_forms(swap: &str, physics: &str) {
    let dir = scratch(&format!("separation-{swap}-{physics}"));
    for mode in ["centralised", "decentralised"] {
        let mission = with_mode(swap, mode, &dir);
        let s = sim(&mission, &["--physics", physics]);
        let what = format!("{swap}, {physics}, {mode}: {s}");
        let d = num(&s["separation"], "min_distance");
        assert!(num(&s, "min_pair_distance_m") >= d - 0.02, "{what}");
        assert!(num(&s, "final_formation_error_m") < 0.05, "{what}");
        assert!(s["formation_time_s"].is_number(), "{what}");
        assert_eq!(s["safety_events"], serde_json::json!([]), "{what}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn ten_agents_swap_through_the_centre_in_both_forms() {
    for physics in ["quadrotor", "point-mass"] {
        swap_in_both_forms("swap10.toml", physics);
    }
}

#[test]
fn fifty_quadrotors_swap_through_the_centre_in_both_forms() {
    swap_in_both_forms("swap50.toml", "quadrotor");
}

#[test]
fn fifty_point_masses_swap_through_the_centre_in_both_forms() {
    swap_in_both_forms("swap50.toml", "point-mass");
}
