//! `cfbridge check` end to end: the paper passes, a failing gain exits 1 naming the condition,
//! a misspelled key exits 2 naming the line, a formation too tight for the separation filter
//! exits 1 naming the pair, and `--json` has the documented shape.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");

fn cfbridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// A copy of the paper's mission with one replacement, in a fresh temporary folder.
fn variant(tag: &str, from: &str, to: &str) -> PathBuf {
    variants(tag, &[(from, to)])
}

/// A copy of the paper's mission with replacements, in a fresh temporary folder.
fn variants(tag: &str, changes: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(PAPER).unwrap();
    for (from, to) in changes {
        assert_eq!(text.matches(from).count(), 1, "`{from}`");
        text = text.replacen(from, to, 1);
    }
    let dir = std::env::temp_dir().join(format!("cfbridge-check-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mission.toml");
    std::fs::write(&path, text).unwrap();
    path
}

const SEPARATION: &str = "separation: spot distance > min_distance";

/// cf2's spot 0.2 m from cf1's (the paper's are 0.8 m apart).
const TIGHT: (&str, &str) = ("offset = [-0.4, 0.45, 0.0]", "offset = [0.2, 0.45, 0.0]");

fn text(o: &[u8]) -> String {
    String::from_utf8_lossy(o).into_owned()
}

fn json(path: &Path) -> (i32, serde_json::Value) {
    let out = cfbridge(&["check", path.to_str().unwrap(), "--json"]);
    let v = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    (out.status.code().unwrap(), v)
}

/// The names of the conditions a `check --json` document says fail.
fn failed_conditions(v: &serde_json::Value) -> Vec<&str> {
    v["conditions"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["holds"] == false)
        .map(|c| c["name"].as_str().unwrap())
        .collect()
}

#[test]
fn paper_mission_passes_with_margins() {
    let out = cfbridge(&["check", PAPER]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", text(&out.stderr));
    for needle in [
        "cf1",
        "ob",
        "gamma_p - theta_p > 0",
        "0.700000",
        "(gamma_v - theta_v) M^2 - gamma M > 0",
        "mu_ij > Phi_ij(d_ij(0))",
        SEPARATION,
        "closest spots cf1-cf2 at t = 0.00 s: 0.8000 m vs min_distance 0.25 m",
        "0.550000",
        "every condition holds",
    ] {
        assert!(stdout.contains(needle), "missing `{needle}` in\n{stdout}");
    }
    let (code, v) = json(Path::new(PAPER));
    assert_eq!(code, 0);
    assert_eq!(v["ok"], true);
    assert_eq!(v["eigenvalues"].as_array().unwrap().len(), 4);
    assert!(v["errors"].as_array().unwrap().is_empty());
    for c in v["conditions"].as_array().unwrap() {
        assert_eq!(c["holds"], true, "{c}");
        assert!(c["margin"].as_f64().unwrap() > 0.0);
        assert!(c["name"].is_string());
    }
    let sep = &v["separation"];
    assert_eq!(sep["mode"], "centralised");
    assert_eq!(sep["applies"], true);
    assert_eq!(sep["min_distance"], 0.25);
    assert_eq!(sep["closest"]["a"], "cf1");
    assert_eq!(sep["closest"]["b"], "cf2");
    assert!((sep["closest"]["distance"].as_f64().unwrap() - 0.8).abs() < 1e-9);
    assert!((sep["closest"]["margin"].as_f64().unwrap() - 0.55).abs() < 1e-9);
}

#[test]
fn spots_closer_than_min_distance_exit_1_naming_both_drones() {
    let path = variants("tight", &[TIGHT]);
    let out = cfbridge(&["check", path.to_str().unwrap()]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}{}", text(&out.stderr));
    let fails: Vec<&str> = stdout.lines().filter(|l| l.starts_with("FAILS")).collect();
    assert_eq!(fails.len(), 1, "{stdout}");
    for needle in [
        SEPARATION,
        "spots of cf1 and cf2 are 0.2000 m apart at t = 0.00 s",
        "min_distance 0.25 m",
        "margin -0.050000",
    ] {
        assert!(fails[0].contains(needle), "missing `{needle}` in\n{stdout}");
    }
    let (code, v) = json(&path);
    assert_eq!(code, 1);
    assert_eq!(v["ok"], false);
    let failed = failed_conditions(&v);
    assert_eq!(failed, [SEPARATION]);
    let closest = &v["separation"]["closest"];
    assert_eq!(
        (closest["a"].as_str(), closest["b"].as_str()),
        (Some("cf1"), Some("cf2"))
    );
    assert!((closest["distance"].as_f64().unwrap() - 0.2).abs() < 1e-9);
    assert!(closest["margin"].as_f64().unwrap() < 0.0);
}

#[test]
fn spots_closer_than_min_distance_pass_with_the_filter_off() {
    let path = variants(
        "tight-off",
        &[TIGHT, ("mode = \"centralised\"", "mode = \"off\"")],
    );
    let out = cfbridge(&["check", path.to_str().unwrap()]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", text(&out.stderr));
    assert!(stdout.contains("every condition holds"), "{stdout}");
    let row = stdout
        .lines()
        .find(|l| l.trim_start().starts_with(SEPARATION))
        .expect("a separation row");
    assert!(
        row.contains("yes") && row.contains("mode = \"off\""),
        "{row}"
    );
    let (code, v) = json(&path);
    assert_eq!(code, 0);
    assert_eq!(v["ok"], true);
    assert_eq!(v["separation"]["mode"], "off");
    assert_eq!(v["separation"]["applies"], false);
    let c = v["conditions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == SEPARATION)
        .unwrap();
    assert_eq!(c["holds"], true);
}

#[test]
fn gamma_p_below_theta_p_exits_1_naming_the_condition() {
    let path = variant("gp", "gamma_p = 2.0", "gamma_p = 1.0");
    let out = cfbridge(&["check", path.to_str().unwrap()]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("FAILS: gamma_p - theta_p > 0 (margin -0.300000"),
        "{stdout}"
    );
    let (code, v) = json(&path);
    assert_eq!(code, 1);
    assert_eq!(v["ok"], false);
    let failed = failed_conditions(&v);
    assert_eq!(failed, ["gamma_p - theta_p > 0"]);
}

#[test]
fn misspelled_key_exits_2_naming_the_line() {
    let path = variant("typo", "theta_v = 1.3", "theta_w = 1.3");
    let line = std::fs::read_to_string(&path)
        .unwrap()
        .lines()
        .position(|l| l.starts_with("theta_w"))
        .unwrap()
        + 1;
    let out = cfbridge(&["check", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    let expected = format!("{}:{line}:1: `law.theta_w`: unknown key", path.display());
    assert!(
        stderr.contains(&expected),
        "expected `{expected}` in\n{stderr}"
    );
    let (code, v) = json(&path);
    assert_eq!(code, 2);
    assert_eq!(v["errors"][0]["line"], line);
    assert_eq!(v["errors"][0]["key"], "law.theta_w");
    assert!(v["separation"].is_null());
}

#[test]
fn missing_file_exits_2_naming_it() {
    let out = cfbridge(&["check", "/nonexistent/cfbridge.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("/nonexistent/cfbridge.toml"));
}

#[test]
fn sim_and_fly_refuse_what_check_refuses_unless_forced() {
    let path = variant("refuse", "gamma_p = 2.0", "gamma_p = 1.0");
    let p = path.to_str().unwrap();
    for cmd in ["sim", "fly"] {
        // Refused before anything connects (`fly` has no radio here: it never gets that far).
        let out = cfbridge(&[cmd, p, "--no-record"]);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{cmd}: {stderr}");
        assert!(
            stderr.contains("`cfbridge check` refuses this mission")
                && stderr.contains("gamma_p - theta_p > 0"),
            "{cmd}: {stderr}"
        );
        assert!(out.stdout.is_empty(), "{cmd}: nothing flown");
    }
    // --force flies it (in the simulator), saying what check thinks.
    let out = cfbridge(&["sim", p, "--no-record", "--force", "--json"]);
    let stderr = text(&out.stderr);
    assert!(stderr.contains("flying it (--force)"), "{stderr}");
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a summary");
    assert_eq!(s["ticks"], 2801, "{stderr}");
}

#[test]
fn a_take_off_through_the_ceiling_is_refused_naming_the_drone() {
    // height = 5 under the paper room's 2.5 m ceiling: check fails the geofence condition,
    // and sim refuses to fly it.
    let path = variant("ceiling", "height = 1.0 ", "height = 5.0 ");
    let (code, v) = json(&path);
    assert_eq!(code, 1, "{v}");
    assert_eq!(
        failed_conditions(&v),
        ["geofence: starts, take-off and spots inside"]
    );
    let c = v["conditions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["holds"] == false)
        .unwrap();
    let detail = c["detail"].as_str().unwrap();
    assert!(detail.contains("cf1's take-off point"), "{detail}");
    assert!(c["margin"].as_f64().unwrap() < -2.0, "{c}");
    let out = cfbridge(&["sim", path.to_str().unwrap(), "--no-record"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("take-off point"),
        "{}",
        text(&out.stderr)
    );
}
