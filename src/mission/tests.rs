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

// [separation].

#[test]
fn separation_defaults() {
    use crate::separation::{FilterMode, Separation};
    let paper = load(PAPER).unwrap();
    assert_eq!(
        paper.separation,
        Separation {
            latency: 0.15,
            ..Separation::default()
        },
        "the paper's file writes the defaults, but a longer prediction for its shared dongle"
    );
    let start = PAPER.find("[separation]").unwrap();
    let end = start + PAPER[start..].find("\n\n").unwrap();
    let without = format!("{}{}", &PAPER[..start], &PAPER[end..]);
    assert!(!without.contains("min_distance ="));
    assert_eq!(load(&without).unwrap().separation, Separation::default());
    let empty = format!("{}[separation]{}", &PAPER[..start], &PAPER[end..]);
    let m = load(&empty).unwrap();
    assert_eq!(m.separation, Separation::default());
    assert_eq!(m.separation.mode, FilterMode::Centralised);
    assert_eq!(m.separation.min_distance, 0.25);
    assert_eq!(m.separation.max_acceleration, 2.0);
    assert_eq!(m.separation.max_speed, Some(1.5));
    assert_eq!(m.separation.latency, 0.1);
    assert_eq!(m.separation.z_scale, 1.0);
    assert_eq!(m.separation.margin, 0.03);
    assert!(m.to_string().contains("separation: centralised filter"));
}

#[test]
fn separation_values_are_read() {
    use crate::separation::FilterMode;
    let text = PAPER
        .replacen("mode = \"centralised\"", "mode = \"decentralised\"", 1)
        .replacen("min_distance = 0.25", "min_distance = 0.3", 1)
        .replacen("max_acceleration = 2.0", "max_acceleration = 4.2", 1)
        .replacen("max_speed = 1.5", "max_speed = 1", 1)
        .replacen("latency = 0.15", "latency = 0", 1)
        .replacen("z_scale = 1.0", "z_scale = 2.5", 1)
        .replacen("margin = 0.03", "margin = 0.0", 1);
    let s = load(&text).unwrap().separation;
    assert_eq!(s.mode, FilterMode::Decentralised);
    assert_eq!(
        (
            s.min_distance,
            s.max_acceleration,
            s.max_speed,
            s.latency,
            s.z_scale,
            s.margin
        ),
        (0.3, 4.2, Some(1.0), 0.0, 2.5, 0.0)
    );
    let off = load(&PAPER.replacen("mode = \"centralised\"", "mode = \"off\"", 1)).unwrap();
    assert_eq!(off.separation.mode, FilterMode::Off);
    assert!(off.to_string().contains("separation: off"));
}

/// Replacing `from` (a whole `key = value` of the paper's [separation]) with `to` gives one
/// problem, about `key`, on that line, saying `says`.
fn bad_separation(from: &str, to: &str, key: &str, says: &str) {
    let p = problems_with(from, to);
    assert_one(&p, key, line_of(PAPER, from), says);
}

#[test]
fn separation_mode_must_be_known() {
    bad_separation(
        "mode = \"centralised\"",
        "mode = \"centralized\"",
        "separation.mode",
        "unknown mode \"centralized\": expected \"centralised\", \"decentralised\" or \"off\"",
    );
    bad_separation(
        "mode = \"centralised\"",
        "mode = 1",
        "separation.mode",
        "invalid type",
    );
}

#[test]
fn separation_min_distance_must_be_positive_and_finite() {
    for bad in ["0", "-0.25", "nan", "inf"] {
        bad_separation(
            "min_distance = 0.25",
            &format!("min_distance = {bad}"),
            "separation.min_distance",
            "must be a positive number",
        );
    }
}

#[test]
fn separation_max_acceleration_fits_the_airframe() {
    for bad in ["0", "-1.0", "4.25", "6.0", "nan", "inf"] {
        bad_separation(
            "max_acceleration = 2.0",
            &format!("max_acceleration = {bad}"),
            "separation.max_acceleration",
            "must be above 0 and at most 4.2 m/s^2",
        );
    }
    let p = problems_with("max_acceleration = 2.0", "max_acceleration = 5");
    assert!(p[0].message.contains("6/sqrt(2)"), "{}", p[0]);
}

#[test]
fn separation_max_speed_must_be_a_positive_number() {
    for bad in ["0", "-1.5", "nan", "inf"] {
        bad_separation(
            "max_speed = 1.5",
            &format!("max_speed = {bad}"),
            "separation.max_speed",
            "must be a positive number",
        );
    }
    bad_separation(
        "max_speed = 1.5",
        "max_speed = \"none\"",
        "separation.max_speed",
        "invalid type",
    );
}

#[test]
fn separation_latency_is_at_most_half_a_second() {
    for bad in ["-0.01", "0.6", "nan", "inf"] {
        bad_separation(
            "latency = 0.15",
            &format!("latency = {bad}"),
            "separation.latency",
            "must be at least 0 and at most 0.5 s",
        );
    }
    assert!(load(&PAPER.replacen("latency = 0.15", "latency = 0.5", 1)).is_ok());
}

#[test]
fn separation_z_scale_is_positive_and_at_most_10() {
    for bad in ["0", "-1.0", "10.5", "nan", "inf"] {
        bad_separation(
            "z_scale = 1.0",
            &format!("z_scale = {bad}"),
            "separation.z_scale",
            "must be above 0 and at most 10",
        );
    }
    assert!(load(&PAPER.replacen("z_scale = 1.0", "z_scale = 10", 1)).is_ok());
}

#[test]
fn separation_margin_is_below_min_distance() {
    for bad in ["-0.01", "nan", "inf"] {
        bad_separation(
            "margin = 0.03",
            &format!("margin = {bad}"),
            "separation.margin",
            "must be a number at least 0",
        );
    }
    for bad in ["0.25", "0.3"] {
        bad_separation(
            "margin = 0.03",
            &format!("margin = {bad}"),
            "separation.margin",
            "must be below min_distance (0.25 m)",
        );
    }
    // Without min_distance, the default's 0.25 m is the bound.
    let text =
        PAPER
            .replacen("min_distance = 0.25", "", 1)
            .replacen("margin = 0.03", "margin = 0.26", 1);
    let p = load(&text).unwrap_err().problems();
    assert_one(
        &p,
        "separation.margin",
        line_of(&text, "margin = 0.26"),
        "below min_distance (0.25 m, its default)",
    );
    // Without margin, a min_distance not above the default margin is blamed.
    let text = PAPER.replacen("margin = 0.03", "", 1).replacen(
        "min_distance = 0.25",
        "min_distance = 0.02",
        1,
    );
    let p = load(&text).unwrap_err().problems();
    assert_one(
        &p,
        "separation.min_distance",
        line_of(&text, "min_distance = 0.02"),
        "above margin (0.03 m, its default)",
    );
}

#[test]
fn separation_unknown_key_names_the_line() {
    bad_separation(
        "max_speed = 1.5",
        "max_sped = 1.5",
        "separation.max_sped",
        "unknown key `max_sped`",
    );
}

// The formation's closest spots.

#[test]
fn closest_spots_of_the_paper() {
    let m = load(PAPER).unwrap();
    let (i, j, t, d) = closest_spots(&m).unwrap();
    assert_eq!(
        (i, j, t),
        (0, 1, 0.0),
        "cf1 and cf2, 0.8 m apart at every time"
    );
    assert!((d - 0.8).abs() < 1e-12, "{d}");
}

#[test]
fn closest_spots_of_a_single_drone() {
    let one = &PAPER[..PAPER.find("[[drone]]\nname = \"cf2\"").unwrap()];
    let m = load(one).unwrap();
    assert_eq!(m.drones.len(), 1);
    assert_eq!(closest_spots(&m), None);
}

#[test]
fn closest_spots_follow_a_scaling_shape() {
    // 1 + 0.5 sin(2 pi t / 8) is smallest (0.5) at t = 6 s: cf1-cf2 0.4 m apart.
    let text = PAPER.replacen(
        "shape = \"constant\"",
        "shape = \"scaling\"\namplitude = 0.5\nperiod_s = 8.0",
        1,
    );
    let m = load(&text).unwrap();
    let (i, j, t, d) = closest_spots(&m).unwrap();
    assert_eq!((i, j), (0, 1));
    assert!((t - 6.0).abs() < 1e-4, "{t}");
    assert!((d - 0.4).abs() < 1e-9, "{d}");
}

#[test]
fn closest_spots_use_z_scale_on_a_rotating_shape() {
    // About x at 10 deg/s, cf1-cf3's 0.9 m along y turns vertical at t = 9 s; with z_scale 2
    // it counts as 0.45 m there.
    let text = PAPER
        .replacen(
            "shape = \"constant\"",
            "shape = \"rotating\"\nrate_deg_s = 10.0\naxis = [1.0, 0.0, 0.0]",
            1,
        )
        .replacen("z_scale = 1.0", "z_scale = 2.0", 1);
    let m = load(&text).unwrap();
    let (i, j, t, d) = closest_spots(&m).unwrap();
    assert_eq!((i, j), (0, 2));
    assert!((t - 9.0).abs() < 1e-4, "{t}");
    assert!((d - 0.45).abs() < 1e-9, "{d}");
    // With z_scale 1 a rotation changes no distance.
    let m = load(&text.replacen("z_scale = 2.0", "z_scale = 1.0", 1)).unwrap();
    let (i, j, _, d) = closest_spots(&m).unwrap();
    assert_eq!((i, j), (0, 1));
    assert!((d - 0.8).abs() < 1e-9, "{d}");
}
