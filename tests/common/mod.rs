//! Helpers shared by the end-to-end tests.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// A `cfbridge sim-server` running in another process, killed on drop.
pub struct SimServer {
    child: Child,
    /// The endpoints it printed, in its order (agents, then obstacle Crazyflies).
    pub uris: Vec<String>,
}

impl SimServer {
    /// Starts `cfbridge sim-server MISSION --base-port 0` and reads its endpoints.
    pub fn start(mission: &str) -> SimServer {
        let mut child = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
            .args(["sim-server", mission, "--base-port", "0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start sim-server");
        let stdout = child.stdout.take().expect("piped stdout");
        let mut uris = Vec::new();
        for line in BufReader::new(stdout).lines() {
            let line = line.expect("sim-server output");
            if line.starts_with("serving") {
                break;
            }
            uris.push(
                line.split_whitespace()
                    .nth(1)
                    .expect("NAME URI")
                    .to_string(),
            );
        }
        SimServer { child, uris }
    }
}

impl SimServer {
    /// Its process id (to stop and continue it; not every test that shares this file does).
    #[allow(dead_code)]
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for SimServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The Python the tests run their independent clients with: `CFBRIDGE_PYTHON`, or `python3`.
#[allow(dead_code)]
pub fn python() -> String {
    std::env::var("CFBRIDGE_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// Whether `py` runs `probe` (a Python program that exits 0 when what a test needs is there).
#[allow(dead_code)]
pub fn python_has(py: &str, probe: &str) -> bool {
    Command::new(py)
        .args(["-c", probe])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}
