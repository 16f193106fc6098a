//! Bitcraze's Python client cflib (>= 0.1.32) against `cfbridge sim-server` over UDP: TOCs,
//! every param, a param write, a 100 Hz log of the state estimate, take-off and landing with
//! the high-level commander (the checks are in `tests/cflib/fly.py`).
//!
//! Runs when the Python named by `CFBRIDGE_PYTHON` (default `python3`) has cflib >= 0.1.32;
//! `.ci/run` installs it in a virtual environment and sets `CFBRIDGE_REQUIRE_CFLIB=1`, which
//! makes a missing cflib a failure rather than a skip.

use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{python, python_has};

fn cflib_available(py: &str) -> bool {
    let probe = "import sys\nfrom importlib.metadata import version\nimport cflib\n\
                 v = tuple(int(x) for x in version('cflib').split('.')[:3])\n\
                 sys.exit(0 if v >= (0, 1, 32) else 1)";
    python_has(py, probe)
}

#[test]
fn cflib_connects_logs_and_flies_over_udp() {
    let py = python();
    if !cflib_available(&py) {
        assert!(
            std::env::var("CFBRIDGE_REQUIRE_CFLIB").is_err(),
            "cflib >= 0.1.32 is required (CFBRIDGE_REQUIRE_CFLIB is set) but {py} has none"
        );
        eprintln!("skipped: {py} has no cflib >= 0.1.32 (pip install 'cflib>=0.1.32')");
        return;
    }
    let mission = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");
    let server = common::SimServer::start(mission);
    let uris = &server.uris;
    assert_eq!(
        uris.len(),
        5,
        "four agents and the obstacle drone: {uris:?}"
    );
    let started = Instant::now();
    let out = Command::new(&py)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/cflib/fly.py"))
        .arg(&uris[1])
        .output()
        .expect("run python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("all checks passed"),
        "cflib run failed ({:?}, {:?}):\n{stdout}\n{}",
        out.status,
        started.elapsed(),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(started.elapsed() < Duration::from_secs(60));
    drop(server);
}
