//! The committed fixture recording (`tests/fixtures/short-v8.mcap`: `cfbridge sim
//! tests/fixtures/short.toml`, seed 0, two seconds of the paper's law phase) is of the current
//! recording format, every message matches its schema, it replays bit-exact and reports.
//! When the format version changes, record it again under the new version's name (and under
//! the same name when the separation filter's revision changes):
//! `cargo run --release -- sim tests/fixtures/short.toml --record tests/fixtures/short-vN.mcap`.
//! The fixture of each older version this build still reads (`record::READS`) stays, and
//! still replays bit-exact: the law's commands always; the filtered ones when it was flown
//! with this build's separation filter revision (the older ones say which they were flown
//! with, and are not compared).

#[path = "common/recording.rs"]
mod recording;

use std::path::Path;

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/short-v8.mcap");

#[test]
fn the_fixture_is_of_the_current_format_and_replays_bit_exact() {
    assert!(
        FIXTURE.ends_with(&format!("-v{}.mcap", cfbridge::record::SCHEMA_VERSION)),
        "the format version changed: record the fixture again (see this file's header)"
    );
    let bytes = std::fs::read(FIXTURE).unwrap();
    let topics = recording::assert_messages_match_their_schemas(&bytes);
    for t in [
        "/mission",
        "/phase",
        "/position",
        "/law/tick",
        "/scene",
        "/health",
    ] {
        assert!(topics.iter().any(|x| x == t), "{t} in {topics:?}");
    }
    let r = cfbridge::replay::replay(Path::new(FIXTURE)).unwrap();
    assert_eq!(r.mismatch, None);
    assert_eq!(r.filter_unchecked, None, "flown with this build's filter");
    assert_eq!(r.truncated, None);
    assert_eq!(r.ticks, 201, "law ticks 0..=200 at 100 Hz");
    let report = cfbridge::report::report(Path::new(FIXTURE)).unwrap();
    assert!(
        report.metrics.min_pair_distance_m > 0.2,
        "{:?}",
        report.metrics
    );
    // The phases, in order, from take-off to the end.
    let phases: Vec<String> = cfbridge::replay::read_topics(Path::new(FIXTURE), |t| t == "/phase")
        .unwrap()
        .messages
        .iter()
        .map(|(_, d)| serde_json::from_slice::<serde_json::Value>(d).unwrap()["phase"].to_string())
        .collect();
    assert_eq!(
        phases,
        ["\"Takeoff\"", "\"Law\"", "\"Landing\"", "\"Done\""]
    );
}

#[test]
fn every_older_format_this_build_reads_still_replays_bit_exact() {
    for v in cfbridge::record::READS {
        let path = format!(
            "{}/tests/fixtures/short-v{v}.mcap",
            env!("CARGO_MANIFEST_DIR")
        );
        assert!(Path::new(&path).exists(), "a fixture of version {v}");
        let r = cfbridge::replay::replay(Path::new(&path)).unwrap();
        assert_eq!(r.mismatch, None, "version {v}");
        // 5 and 6 were flown with revision 1 of the filter, 7 with revision 3.
        let revision = match v {
            "5" | "6" => Some("1".to_string()),
            "7" => Some("3".to_string()),
            _ => None,
        };
        assert_eq!(r.filter_unchecked, revision, "version {v}");
        assert_eq!(r.truncated, None, "version {v}");
        assert_eq!(r.ticks, 201, "version {v}");
    }
}
