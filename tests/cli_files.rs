//! The command line and the files it leaves: a recording is never overwritten unless asked,
//! `replay` and `export` exit 3 on a recording that ends early (saying how much they used),
//! and a closed standard output ends a command quietly.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml");

fn cfbridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cfbridge"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn text(o: &[u8]) -> String {
    String::from_utf8_lossy(o).into_owned()
}

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cfbridge-files-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn record(path: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["sim", PAPER, "--json", "--record", path.to_str().unwrap()];
    args.extend_from_slice(extra);
    cfbridge(&args)
}

#[test]
fn recordings_are_never_overwritten_and_incomplete_ones_exit_3() {
    let dir = scratch("overwrite");
    let path = dir.join("flight.mcap");
    let first = record(&path, &[]);
    assert_eq!(first.status.code(), Some(0), "{}", text(&first.stderr));
    let bytes = std::fs::read(&path).unwrap();

    // A second flight to the same file is refused before anything flies, the file intact.
    let again = record(&path, &[]);
    assert_eq!(again.status.code(), Some(2));
    let stderr = text(&again.stderr);
    assert!(
        stderr.contains("flight.mcap") && stderr.contains("--overwrite"),
        "{stderr}"
    );
    assert!(again.stdout.is_empty(), "nothing flown");
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    // --overwrite replaces it (the same seed: the same bytes).
    let replaced = record(&path, &["--overwrite"]);
    assert_eq!(
        replaced.status.code(),
        Some(0),
        "{}",
        text(&replaced.stderr)
    );
    assert_eq!(std::fs::read(&path).unwrap(), bytes);

    // The whole file replays and exports: exit 0.
    let p = path.to_str().unwrap();
    let out = cfbridge(&["replay", p]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stdout));
    let csv = dir.join("csv");
    let out = cfbridge(&["export", p, "--csv", csv.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));

    // Cut in half (a kill, a full disk): both use what is there, say so, and exit 3.
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let c = cut.to_str().unwrap();
    let out = cfbridge(&["replay", c]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stdout));
    assert!(
        text(&out.stdout).contains("incomplete"),
        "{}",
        text(&out.stdout)
    );
    assert!(
        text(&out.stderr).contains("ends early"),
        "{}",
        text(&out.stderr)
    );
    let out = cfbridge(&["export", c, "--csv", dir.join("cut-csv").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(3));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("ends early") && stderr.contains("messages before it"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_closed_standard_output_ends_quietly() {
    for args in [vec!["check", PAPER], vec!["check", PAPER, "--json"]] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_cfbridge"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes away before the first line is written.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let stderr = text(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert_eq!(out.status.code(), Some(0), "{args:?}: {stderr}");
    }
}
