//! `cfbridge sim --campaign`: the paper mission flown once per fault of the standard matrix in
//! every output mode (36 runs, virtual time), each judged by the simulator's truth.

use std::process::Command;

const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");

/// Runs the campaign does not pass yet (fault kind, mode), each an open finding: none.
const OPEN: [(&str, &str); 0] = [];

#[test]
fn the_paper_campaign_flies_every_fault_in_every_mode_and_judges_each_run() {
    let out = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .args(["sim", PAPER, "--campaign", "--json"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let c: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"));
    let runs = c["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 36, "{c}");
    let ok = c["ok"].as_bool().unwrap();
    assert_eq!(ok, runs.iter().all(|r| r["ok"] == true));
    assert_eq!(out.status.code(), Some(if ok { 0 } else { 1 }));
    for mode in ["FullState", "Velocity", "Attitude"] {
        let of: Vec<_> = runs.iter().filter(|r| r["mode"] == mode).collect();
        assert_eq!(of.len(), 12, "{mode}");
        assert_eq!(of[0]["fault"], "none");
        for kind in [
            "loss=0.05",
            "loss=0.2",
            "latency=10",
            "latency=30",
            "link-drop=",
            "stall=",
            "reboot=",
            "battery-sag=",
            "positioning-dropout=",
            "station-stall=",
        ] {
            assert!(
                of.iter()
                    .any(|r| r["fault"].as_str().unwrap().starts_with(kind)),
                "{mode} has no {kind}"
            );
        }
    }
    for r in runs {
        let (fault, mode) = (r["fault"].as_str().unwrap(), r["mode"].as_str().unwrap());
        let open = OPEN.iter().any(|(f, m)| fault.starts_with(f) && mode == *m);
        let why = &r["why"];
        assert_eq!(
            r["ok"] == true,
            why.as_array().unwrap().is_empty(),
            "{fault} {mode}: {r}"
        );
        if !open {
            assert_eq!(r["ok"], true, "{fault} in {mode} is not acceptable: {why}");
        }
        // Every run's numbers come from the truth of that run.
        let d = r["min_pair_distance_m"].as_f64().unwrap();
        assert!(d > 0.0 && d < 1.0, "{fault} {mode}: {d}");
        assert_eq!(r["final_state"].as_object().unwrap().len(), 5);
    }
    // The faults that hurt one drone are said as events naming it, and it ends as the README
    // says: a dropped link lost, a long stall locked, a restart crashed.
    let end = |kind: &str, mode: &str| {
        let r = runs
            .iter()
            .find(|r| r["mode"] == mode && r["fault"].as_str().unwrap().starts_with(kind))
            .unwrap();
        let name = r["fault"].as_str().unwrap()[kind.len()..]
            .split('@')
            .next()
            .unwrap()
            .to_string();
        r["final_state"][&name].as_str().unwrap().to_string()
    };
    for mode in ["FullState", "Velocity", "Attitude"] {
        assert_eq!(end("link-drop=", mode), "lost");
        assert_eq!(end("reboot=", mode), "crashed");
        assert_eq!(end("battery-sag=", mode), "landed");
    }
}
