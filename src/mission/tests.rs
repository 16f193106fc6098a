//! Tests of mission loading: the paper's file, and one test per kind of bad input, each
//! checking that the error names the line and the key.

use nalgebra::Vector3;

use super::*;
use crate::law::{Gains, Zones};

const PAPER: &str = include_str!("../../config/paper.toml");

fn load(text: &str) -> Result<Mission, MissionError> {
    Mission::parse(text, "m.toml")
}

/// Replaces `from` (which must occur once) with `to` and returns the problems.
fn problems_with(from: &str, to: &str) -> Vec<Problem> {
    assert_eq!(PAPER.matches(from).count(), 1, "`{from}` must occur once");
    match load(&PAPER.replacen(from, to, 1)) {
        Ok(_) => panic!("replacing `{from}` with `{to}` should fail"),
        Err(e) => e.problems(),
    }
}

/// The 1-based line of the first occurrence of `needle` in `text`.
fn line_of(text: &str, needle: &str) -> usize {
    line_col(text, text.find(needle).expect(needle)).0
}

fn assert_one(problems: &[Problem], key: &str, line: usize, says: &str) {
    assert_eq!(problems.len(), 1, "{problems:#?}");
    let p = &problems[0];
    assert_eq!(p.key, key, "{p}");
    assert_eq!(p.line, line, "{p}");
    assert!(p.message.contains(says), "{p}");
    assert!(p.to_string().starts_with(&format!("m.toml:{line}:")), "{p}");
}

#[test]
fn paper_mission_has_the_papers_values() {
    let m = load(PAPER).unwrap();
    assert_eq!(m.name, "paper");
    assert_eq!(*m.law.gains(), Gains::PAPER);
    let names: Vec<_> = m.drones.iter().map(|d| d.name.as_str()).collect();
    assert_eq!(names, ["cf1", "cf2", "cf3", "cf4"]);
    let offsets: Vec<_> = m.drones.iter().map(|d| d.offset).collect();
    assert_eq!(
        offsets,
        [
            Vector3::new(0.4, 0.45, 0.0),
            Vector3::new(-0.4, 0.45, 0.0),
            Vector3::new(0.4, -0.45, 0.0),
            Vector3::new(-0.4, -0.45, 0.0)
        ]
    );
    assert_eq!(m.law.delta(), &[1.0, 0.0, 0.0, 0.0]);
    assert!(m.drones.iter().all(|d| d.zones == Zones::PAPER));
    assert_eq!(m.law.graph().edge_count(), 6);
    assert_eq!(m.law.graph().weight(1, 3), 1.0);
    assert_eq!(m.drones[1].initial_position, Vector3::new(-1.05, -0.5, 0.0));
    assert_eq!(m.obstacles.len(), 1);
    assert_eq!(
        m.obstacles[0].initial_position(),
        Vector3::new(0.2, 0.2, 0.0)
    );
    assert!(matches!(
        m.obstacles[0].kind,
        ObstacleKind::Drone { fly: true, .. }
    ));
    assert_eq!(
        m.takeoff,
        Takeoff {
            height: 1.0,
            duration: 2.5
        }
    );
    assert_eq!(m.land, Land { duration: 2.5 });
    assert_eq!(m.rate_hz, 100.0);
    let r = m.law.reference();
    assert_eq!(r.duration(), 28.0);
    assert_eq!(r.at(0.0).p, Vector3::new(-1.5, 0.0, 1.0));
    assert!((r.at(15.0).v - Vector3::new(0.4, 0.0, 0.0)).norm() < 1e-12);
    assert_eq!(r.at(21.5).p, Vector3::new(1.5, 0.0, 1.0));
    assert_eq!(m.duration(), 33.0);
    assert_eq!(m.object_names(), ["cf1", "cf2", "cf3", "cf4", "ob"]);
    assert_eq!(m.text, PAPER);
    // The display names every drone.
    let shown = m.to_string();
    assert!(shown.contains("cf4") && shown.contains("ob") && shown.contains("0.4"));
}

#[test]
fn misspelled_key_names_the_line_and_key() {
    let p = problems_with("gamma_p = 2.0", "gama_p = 2.0");
    assert_one(
        &p,
        "law.gama_p",
        line_of(PAPER, "gamma_p = 2.0"),
        "unknown key `gama_p`",
    );
}

#[test]
fn misspelled_key_in_an_array_table() {
    let p = problems_with("knows_reference = true", "knows_referense = true");
    assert_one(
        &p,
        "drone[0].knows_referense",
        line_of(PAPER, "knows_reference = true"),
        "unknown key",
    );
}

#[test]
fn wrong_type_names_the_line() {
    let p = problems_with("mu = 0.5 ", "mu = \"half\" ");
    assert_one(&p, "law.mu", line_of(PAPER, "mu = 0.5 "), "invalid type");
}

#[test]
fn missing_key_is_named() {
    let p = problems_with("duration = 2.5\n\n# The law phase", "\n# The law phase");
    assert_eq!(p.len(), 1, "{p:?}");
    assert_eq!(p[0].key, "phases.takeoff.duration");
    assert_eq!(p[0].message, "missing key");
}

#[test]
fn not_toml_at_all() {
    let p = load("[law\n").unwrap_err().problems();
    assert_eq!(p[0].line, 1);
    assert!(p[0].message.contains("not valid TOML"), "{:?}", p[0]);
}

#[test]
fn d_r_not_below_d_c() {
    let p = problems_with("d_r = 0.4 ", "d_r = 0.8 ");
    assert_one(
        &p,
        "law.d_r",
        line_of(PAPER, "d_r = 0.4 "),
        "smaller than d_c",
    );
}

#[test]
fn lambda_not_below_mu() {
    let p = problems_with("lambda = 1e-3", "lambda = 0.6");
    assert_one(
        &p,
        "law.lambda",
        line_of(PAPER, "lambda = 1e-3"),
        "smaller than mu",
    );
}

#[test]
fn per_drone_zones_are_checked_where_they_are_set() {
    let p = problems_with("name = \"cf2\"", "name = \"cf2\"\nd_c = 0.3");
    assert_eq!(p.len(), 1, "{p:?}");
    assert_eq!(
        p[0].key, "drone[1].d_c",
        "the key the drone wrote is blamed"
    );
    assert_eq!(p[0].line, line_of(PAPER, "name = \"cf2\"") + 1);
    assert!(p[0].message.contains("smaller than d_c"));
}

#[test]
fn duplicate_names() {
    let p = problems_with("name = \"cf3\"", "name = \"cf1\"");
    assert_one(
        &p,
        "drone[2].name",
        line_of(PAPER, "name = \"cf3\""),
        "duplicate name `cf1`",
    );
    let p = problems_with("name = \"ob\"", "name = \"cf4\"");
    assert_one(
        &p,
        "obstacle[0].name",
        line_of(PAPER, "name = \"ob\""),
        "duplicate name",
    );
}

#[test]
fn duplicate_and_bad_uris() {
    let p = problems_with("E7E7E7E704\"", "E7E7E7E701\"");
    assert_one(
        &p,
        "drone[3].uri",
        line_of(PAPER, "E7E7E7E704"),
        "already the link of `cf1`",
    );
    let p = problems_with("radio://0/80/2M/E7E7E7E702", "radio://0/200/2M/E7E7E7E702");
    assert_one(&p, "drone[1].uri", line_of(PAPER, "E7E7E7E702"), "channel");
}

#[test]
fn disconnected_graph() {
    let p = problems_with(
        "kind = \"complete\"\nweight = 1.0",
        "kind = \"explicit\"\n[[graph.edge]]\nbetween = [\"cf1\", \"cf2\"]\n[[graph.edge]]\nbetween = [\"cf3\", \"cf4\"]",
    );
    assert_eq!(p.len(), 1, "{p:?}");
    assert_eq!(p[0].key, "graph");
    assert_eq!(p[0].line, line_of(PAPER, "[graph]"));
    assert!(
        p[0].message.contains("{cf1, cf2} and {cf3, cf4}"),
        "{}",
        p[0]
    );
}

#[test]
fn ring_and_explicit_graphs_load() {
    let m = load(&PAPER.replacen("kind = \"complete\"", "kind = \"ring\"", 1)).unwrap();
    assert_eq!(m.law.graph().edge_count(), 4);
    let text = PAPER.replacen(
        "kind = \"complete\"\nweight = 1.0",
        "kind = \"explicit\"\n[[graph.edge]]\nbetween = [\"cf1\", \"cf2\"]\nweight = 2.0\n[[graph.edge]]\nbetween = [\"cf2\", \"cf3\"]\n[[graph.edge]]\nbetween = [\"cf4\", \"cf3\"]",
        1,
    );
    let m = load(&text).unwrap();
    assert_eq!(m.law.graph().weight(1, 0), 2.0);
    assert_eq!(m.law.graph().weight(2, 3), 1.0);
    assert_eq!(m.graph_kind, GraphKind::Explicit);
}

#[test]
fn bad_edges_are_named() {
    let p = problems_with(
        "kind = \"complete\"\nweight = 1.0",
        "kind = \"explicit\"\n[[graph.edge]]\nbetween = [\"cf1\", \"ob\"]\n[[graph.edge]]\nbetween = [\"cf1\", \"nobody\"]\n[[graph.edge]]\nbetween = [\"cf1\", \"cf2\", \"cf3\"]",
    );
    let keys: Vec<_> = p.iter().map(|x| x.key.as_str()).collect();
    assert!(keys.contains(&"graph.edge[0].between"), "{p:#?}");
    assert!(p.iter().any(|x| x.message.contains("`nobody`")));
    assert!(p.iter().any(|x| x.message.contains("exactly two")));
}

#[test]
fn no_leader() {
    let p = problems_with("knows_reference = true", "knows_reference = false");
    assert_one(
        &p,
        "drone[*].knows_reference",
        line_of(PAPER, "[[drone]]"),
        "no drone knows the reference",
    );
}

#[test]
fn pair_overrides() {
    let text = PAPER.replacen(
        "[graph]",
        "[[law.pair]]\nbetween = [\"cf1\", \"ob\"]\nd_r = 0.5\nd_c = 0.9\n\n[graph]",
        1,
    );
    let m = load(&text).unwrap();
    let z = m.law.zones().get(0, 4);
    assert_eq!((z.d_r, z.d_c, z.mu), (0.5, 0.9, 0.5));
    assert_eq!(m.law.zones().get(1, 4).d_r, 0.4);
    let text = PAPER.replacen(
        "[graph]",
        "[[law.pair]]\nbetween = [\"cf1\", \"cf2\"]\nlambda = 0.9\n\n[graph]",
        1,
    );
    let p = load(&text).unwrap_err().problems();
    assert_eq!(
        p.len(),
        1,
        "both directions fail alike: reported once: {p:?}"
    );
    assert_eq!(p[0].key, "law.pair[0].lambda");
}

#[test]
fn obstacle_kinds() {
    let fixed = PAPER.replacen(
        "kind = \"drone\"\nuri = \"radio://0/80/2M/E7E7E7E705\"\ninitial_position = [0.2, 0.2, 0.0]",
        "kind = \"fixed\"\nposition = [0.2, 0.2, 1.0]",
        1,
    );
    let m = load(&fixed).unwrap();
    assert_eq!(
        m.obstacles[0].kind,
        ObstacleKind::Fixed {
            position: Vector3::new(0.2, 0.2, 1.0)
        }
    );
    let p = problems_with("kind = \"drone\"", "kind = \"tree\"");
    assert_one(
        &p,
        "obstacle[0].kind",
        line_of(PAPER, "kind = \"drone\""),
        "unknown obstacle kind",
    );
    let p = problems_with("kind = \"drone\"", "kind = \"fixed\"");
    assert!(
        p.iter()
            .any(|x| x.key == "obstacle[0].position" && x.message == "missing key")
    );
    assert!(p.iter().any(|x| x.key == "obstacle[0].uri"));
}

#[test]
fn legs_must_move_forward_in_time() {
    let p = problems_with("until = 21.5", "until = 12.0");
    assert_one(
        &p,
        "phases.law.legs[1]",
        line_of(PAPER, "until = 21.5"),
        "not after the previous",
    );
}

#[test]
fn shapes() {
    let m = load(&PAPER.replacen(
        "shape = \"constant\"",
        "shape = \"rotating\"\nrate_deg_s = 5.0",
        1,
    ))
    .unwrap();
    assert!(!m.law.shape().is_constant());
    let p = problems_with(
        "shape = \"constant\"",
        "shape = \"scaling\"\namplitude = 1.5",
    );
    let keys: Vec<_> = p.iter().map(|x| x.key.as_str()).collect();
    assert!(keys.contains(&"formation.period_s"), "{p:?}");
    let p = problems_with("shape = \"constant\"", "shape = \"square\"");
    assert_eq!(p[0].key, "formation.shape");
}

#[test]
fn several_problems_are_all_reported_in_file_order() {
    let text = PAPER
        .replacen("d_r = 0.4 ", "d_r = 0.9 ", 1)
        .replacen("name = \"cf3\"", "name = \"cf1\"", 1)
        .replacen("height = 1.0", "height = -1.0", 1);
    let p = load(&text).unwrap_err().problems();
    assert_eq!(p.len(), 3, "{p:#?}");
    assert!(p.windows(2).all(|w| w[0].line <= w[1].line));
}

#[test]
fn vectors_need_exactly_three_numbers() {
    let p = problems_with(
        "offset = [0.4, 0.45, 0.0]",
        "offset = [0.4, 0.45, 0.0, 1.0]",
    );
    assert_one(
        &p,
        "drone[0].offset",
        line_of(PAPER, "offset = [0.4, 0.45, 0.0]"),
        "three numbers",
    );
    let p = problems_with("offset = [0.4, 0.45, 0.0]", "offset = [0.4, 0.45]");
    assert_one(
        &p,
        "drone[0].offset",
        line_of(PAPER, "offset = [0.4, 0.45, 0.0]"),
        "three numbers",
    );
}

#[test]
fn absurd_sizes_are_refused() {
    let p = problems_with(
        "kind = \"complete\"\nweight = 1.0",
        "kind = \"complete\"\nweight = 1e308",
    );
    assert_one(
        &p,
        "graph.weight",
        line_of(PAPER, "kind = \"complete\"") + 1,
        "out of range",
    );
    let p = problems_with("d_c = 0.7 ", "d_c = 1.7e308 ");
    assert!(
        p.iter()
            .any(|x| x.key == "law.d_c" && x.message.contains("out of range")),
        "{p:?}"
    );
    let p = problems_with("to = [1.5, 0.0, 1.0]", "to = [1e4, 0.0, 1.0]");
    assert_one(
        &p,
        "phases.law.legs[1]",
        line_of(PAPER, "to = [1.5, 0.0, 1.0]"),
        "m/s",
    );
}

#[test]
fn the_check_uses_positions_after_take_off() {
    // A fixed obstacle where cf1 will be after take-off: the start is not collision-free.
    let text = PAPER.replacen(
        "kind = \"drone\"\nuri = \"radio://0/80/2M/E7E7E7E705\"\ninitial_position = [0.2, 0.2, 0.0]",
        "kind = \"fixed\"\nposition = [-2.0, -0.4, 1.0]",
        1,
    );
    let m = load(&text).unwrap();
    let start = m.law_start_positions();
    assert_eq!(start[0], Vector3::new(-2.0, -0.4, 1.0));
    assert_eq!(start[4], Vector3::new(-2.0, -0.4, 1.0));
    let r = crate::theorem::check(&m.law, &start, &m.object_names());
    assert!(!r.ok());
    let paper = load(PAPER).unwrap();
    assert_eq!(
        paper.law_start_positions()[4],
        Vector3::new(0.2, 0.2, 1.0),
        "the flown obstacle rises"
    );
}

#[test]
fn unreadable_file_names_the_path() {
    let e = Mission::load("/nonexistent/mission.toml").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/mission.toml"));
}
