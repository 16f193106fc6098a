//! From the file as written ([`super::file`]) to a [`Mission`]: every check beyond types, each
//! problem recorded at its place in the file. All problems are collected, not just the first.

use std::collections::{HashMap, HashSet};
use std::ops::Range;
use std::path::Path;

use nalgebra::Vector3;
use toml::Spanned;

use super::error::Problems;
use super::file::{
    DroneTable, FormationTable, LegTable, MissionFile, ObstacleTable, PairTable, SeparationTable,
    Vec3,
};
use super::{
    BreachAction, Drone, GraphKind, Land, LinkLostAction, Mission, MissionError, Obstacle,
    ObstacleKind, OnMissing, Radios, Safety, Station, Takeoff,
};
use crate::law::{
    FormationLaw, Gains, Graph, LawSpec, LegSpec, Reference, ReferenceError, Shape, ZoneTable,
    Zones,
};
use crate::separation::{FilterMode, Separation, max_braking};
use crate::uri::LinkUri;
use cfbridge_sim::link::DongleKind;

/// Default law rate, Hz.
pub const DEFAULT_RATE_HZ: f64 = 100.0;

/// Largest coordinate a mission may use, m: an indoor (or field) swarm, not a typo.
pub const MAX_COORDINATE: f64 = 10_000.0;
/// Largest gain, weight or potential constant: beyond, the numbers mean a slip.
pub const MAX_GAIN: f64 = 1e4;
/// Largest zone radius, m.
pub const MAX_RADIUS: f64 = 100.0;
/// Fastest reference leg, m/s.
pub const MAX_REFERENCE_SPEED: f64 = 50.0;
/// Largest `separation.latency`, s.
pub const MAX_SEPARATION_LATENCY: f64 = 0.5;
/// Largest `separation.z_scale`.
pub const MAX_Z_SCALE: f64 = 10.0;

pub(super) fn parse(text: &str, path: &Path) -> Result<Mission, MissionError> {
    let file = path.display().to_string();
    let invalid = |problems| MissionError::Invalid {
        path: path.to_path_buf(),
        problems,
    };
    let mut p = Problems::new(file, text);
    let de = match toml::Deserializer::parse(text) {
        Ok(de) => de,
        Err(e) => {
            p.at(e.span(), "", format!("not valid TOML: {}", e.message()));
            return Err(invalid(p.into_sorted()));
        }
    };
    let raw: MissionFile = match serde_path_to_error::deserialize(de) {
        Ok(raw) => raw,
        Err(e) => {
            let (key, message) = describe(&e.path().to_string(), e.inner().message());
            p.at(e.inner().span(), key, message);
            return Err(invalid(p.into_sorted()));
        }
    };
    match build(raw, text, path, &mut p) {
        Some(m) if p.is_empty() => Ok(m),
        _ => Err(invalid(p.into_sorted())),
    }
}

/// The key path and message of a serde error, made readable: no serde-internal segments, and
/// a missing field named in the path.
fn describe(path: &str, message: &str) -> (String, String) {
    let mut key = path
        .replace(".$__serde_spanned_private_value", "")
        .replace("$__serde_spanned_private_value", "");
    if key == "." {
        key.clear();
    }
    let mut message = message.to_string();
    if let Some(field) = message
        .strip_prefix("missing field `")
        .and_then(|m| m.strip_suffix('`'))
    {
        key = if key.is_empty() {
            field.to_string()
        } else {
            format!("{key}.{field}")
        };
        message = "missing key".to_string();
    } else if let Some(rest) = message.strip_prefix("unknown field `") {
        message = format!("unknown key `{rest}").replace(", expected", "; expected");
    }
    (key, message)
}

fn span<T>(s: &Spanned<T>) -> Option<Range<usize>> {
    Some(s.span())
}

/// A finite number of plausible size (|x| <= MAX_GAIN), else a problem at its place.
fn finite(p: &mut Problems, v: &Spanned<f64>, key: &str) -> f64 {
    let x = *v.get_ref();
    if !x.is_finite() {
        p.at(span(v), key, format!("must be a finite number, got {x}"));
    } else if x.abs() > MAX_GAIN {
        p.at(
            span(v),
            key,
            format!("{x} is out of range (at most {MAX_GAIN} in size)"),
        );
    }
    x
}

/// A positive finite number of plausible size, else a problem at its place.
fn positive(p: &mut Problems, v: &Spanned<f64>, key: &str) -> f64 {
    let x = *v.get_ref();
    if !(x.is_finite() && x > 0.0) {
        p.at(span(v), key, format!("must be a positive number, got {x}"));
    } else if x > MAX_GAIN {
        p.at(
            span(v),
            key,
            format!("{x} is out of range (at most {MAX_GAIN})"),
        );
    }
    x
}

/// The value of `v`, after a problem at `key` saying `expect` unless it is finite and `ok`.
fn within(
    p: &mut Problems,
    v: &Spanned<f64>,
    key: &str,
    ok: impl Fn(f64) -> bool,
    expect: String,
) -> f64 {
    let x = *v.get_ref();
    if !(x.is_finite() && ok(x)) {
        p.at(span(v), key, format!("{expect}, got {x}"));
    }
    x
}

fn finite3(p: &mut Problems, v: &Spanned<Vec3>, key: &str) -> Vector3<f64> {
    let x = v.get_ref().0;
    if !x.iter().all(|c| c.is_finite()) {
        p.at(
            span(v),
            key,
            format!("must be three finite numbers, got {x:?}"),
        );
    } else if x.iter().any(|c| c.abs() > MAX_COORDINATE) {
        p.at(
            span(v),
            key,
            format!("{x:?} is more than {MAX_COORDINATE} m from the origin on an axis"),
        );
    }
    Vector3::from(x)
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
}

/// The four zone keys of one table, each optional, with where they stand.
struct ZoneOverrides<'a> {
    d_r: Option<&'a Spanned<f64>>,
    d_c: Option<&'a Spanned<f64>>,
    mu: Option<&'a Spanned<f64>>,
    lambda: Option<&'a Spanned<f64>>,
}

impl ZoneOverrides<'_> {
    fn any(&self) -> bool {
        self.d_r.is_some() || self.d_c.is_some() || self.mu.is_some() || self.lambda.is_some()
    }

    fn get(&self, field: &str) -> Option<&Spanned<f64>> {
        match field {
            "d_r" => self.d_r,
            "d_c" => self.d_c,
            "mu" => self.mu,
            _ => self.lambda,
        }
    }

    fn apply(&self, base: Zones) -> Zones {
        let v = |o: Option<&Spanned<f64>>, d: f64| o.map_or(d, |s| *s.get_ref());
        Zones {
            d_r: v(self.d_r, base.d_r),
            d_c: v(self.d_c, base.d_c),
            mu: v(self.mu, base.mu),
            lambda: v(self.lambda, base.lambda),
        }
    }
}

/// Records the problems of `zones`, blaming the key the table set (`prefix.field`) or, for a
/// value the table inherited, the table itself.
fn check_zones(
    p: &mut Problems,
    zones: &Zones,
    keys: &ZoneOverrides<'_>,
    prefix: &str,
    table: Option<Range<usize>>,
    inherited_from: &str,
) {
    for (field, message) in zones.problems() {
        // Blame the key this table wrote: d_r >= d_c written as a small d_c is d_c's fault.
        let partner = match field {
            "d_r" => Some("d_c"),
            "lambda" => Some("mu"),
            _ => None,
        };
        let blamed = match (
            keys.get(field),
            partner.and_then(|f| keys.get(f).map(|s| (f, s))),
        ) {
            (Some(s), _) => Some((field, s)),
            (None, Some((f, s))) => Some((f, s)),
            (None, None) => None,
        };
        match blamed {
            Some((f, s)) => p.at(span(s), format!("{prefix}.{f}"), message),
            None => p.at(
                table.clone(),
                format!("{prefix}.{field}"),
                format!("{message} ({field} taken from {inherited_from})"),
            ),
        }
    }
    for (field, v) in [("d_r", zones.d_r), ("d_c", zones.d_c)] {
        if v > MAX_RADIUS {
            let at = keys.get(field).map(span).unwrap_or(table.clone());
            p.at(
                at,
                format!("{prefix}.{field}"),
                format!("{v} m is out of range (at most {MAX_RADIUS} m)"),
            );
        }
    }
}

fn drone_zones(d: &DroneTable) -> ZoneOverrides<'_> {
    ZoneOverrides {
        d_r: d.d_r.as_ref(),
        d_c: d.d_c.as_ref(),
        mu: d.mu.as_ref(),
        lambda: d.lambda.as_ref(),
    }
}

fn pair_zones(d: &PairTable) -> ZoneOverrides<'_> {
    ZoneOverrides {
        d_r: d.d_r.as_ref(),
        d_c: d.d_c.as_ref(),
        mu: d.mu.as_ref(),
        lambda: d.lambda.as_ref(),
    }
}

fn link_uri(p: &mut Problems, s: &Spanned<String>, key: &str) -> Option<LinkUri> {
    match s.get_ref().parse::<LinkUri>() {
        Ok(u) => Some(u),
        Err(e) => {
            p.at(span(s), key, e.to_string());
            None
        }
    }
}

/// Two object names, resolved to indices; problems for anything else.
fn two_names(
    p: &mut Problems,
    between: &Spanned<Vec<Spanned<String>>>,
    key: &str,
    index: &HashMap<String, usize>,
) -> Option<(usize, usize)> {
    let names = between.get_ref();
    if names.len() != 2 {
        p.at(
            span(between),
            key,
            format!("needs exactly two names, got {}", names.len()),
        );
        return None;
    }
    let mut out = [0usize; 2];
    let mut ok = true;
    for (k, n) in names.iter().enumerate() {
        match index.get(n.get_ref()) {
            Some(&i) => out[k] = i,
            None => {
                p.at(
                    span(n),
                    key,
                    format!("`{}` is not the name of a drone or obstacle", n.get_ref()),
                );
                ok = false;
            }
        }
    }
    if ok && out[0] == out[1] {
        p.at(span(between), key, "names the same object twice");
        return None;
    }
    ok.then_some((out[0], out[1]))
}

fn build(raw: MissionFile, text: &str, path: &Path, p: &mut Problems) -> Option<Mission> {
    let n = raw.drone.len();
    if n == 0 {
        p.at(None, "drone", "the mission has no [[drone]]");
    }

    // Names, unique over drones and obstacles; object k = drone k, obstacle k = object n + k.
    let mut index: HashMap<String, usize> = HashMap::new();
    let named = raw
        .drone
        .iter()
        .map(|d| (&d.get_ref().name, "drone"))
        .chain(raw.obstacle.iter().map(|o| (&o.get_ref().name, "obstacle")));
    for (k, (name, what)) in named.enumerate() {
        let key = if k < n {
            format!("drone[{k}].name")
        } else {
            format!("obstacle[{}].name", k - n)
        };
        let s = name.get_ref();
        if !valid_name(s) {
            p.at(
                span(name),
                &key,
                format!("`{s}` is not a name: use letters, digits, `_`, `-` or `.`"),
            );
        } else if let Some(&first) = index.get(s) {
            let other = if first < n { "drone" } else { "obstacle" };
            p.at(
                span(name),
                &key,
                format!("duplicate name `{s}`: a {other} earlier in the file has it (this one is a {what})"),
            );
        } else {
            index.insert(s.clone(), k);
        }
    }

    // [law]: gains and default zones.
    let law = raw.law.get_ref();
    let gains = Gains {
        gamma: finite(p, &law.gamma, "law.gamma"),
        gamma_p: finite(p, &law.gamma_p, "law.gamma_p"),
        gamma_v: finite(p, &law.gamma_v, "law.gamma_v"),
        theta_p: finite(p, &law.theta_p, "law.theta_p"),
        theta_v: finite(p, &law.theta_v, "law.theta_v"),
    };
    let default_keys = ZoneOverrides {
        d_r: Some(&law.d_r),
        d_c: Some(&law.d_c),
        mu: Some(&law.mu),
        lambda: Some(&law.lambda),
    };
    let defaults = default_keys.apply(Zones::PAPER);
    check_zones(p, &defaults, &default_keys, "law", span(&raw.law), "[law]");
    let default_ok = defaults.problems().is_empty();

    // Drones.
    let mut uris: HashMap<LinkUri, String> = HashMap::new();
    let mut claim_uri =
        |p: &mut Problems, uri: Option<LinkUri>, s: &Spanned<String>, key: &str, owner: &str| {
            let uri = uri?;
            if let Some(first) = uris.get(&uri) {
                p.at(
                    span(s),
                    key,
                    format!("`{uri}` is already the link of `{first}`"),
                );
            } else {
                uris.insert(uri.clone(), owner.to_string());
            }
            Some(uri)
        };
    let mut drones = Vec::with_capacity(n);
    for (k, sd) in raw.drone.iter().enumerate() {
        let d = sd.get_ref();
        let prefix = format!("drone[{k}]");
        let uri = link_uri(p, &d.uri, &format!("{prefix}.uri"));
        let uri = claim_uri(p, uri, &d.uri, &format!("{prefix}.uri"), d.name.get_ref());
        let keys = drone_zones(d);
        let zones = keys.apply(defaults);
        if keys.any() && default_ok {
            check_zones(p, &zones, &keys, &prefix, span(sd), "[law]");
        }
        drones.push(Drone {
            name: d.name.get_ref().clone(),
            uri: uri.unwrap_or(LinkUri::Udp {
                host: String::new(),
                port: 1,
            }),
            initial_position: finite3(
                p,
                &d.initial_position,
                &format!("{prefix}.initial_position"),
            ),
            offset: finite3(p, &d.offset, &format!("{prefix}.offset")),
            knows_reference: d.knows_reference,
            zones,
        });
    }
    if n > 0 && !drones.iter().any(|d| d.knows_reference) {
        p.at(
            span(&raw.drone[0]),
            "drone[*].knows_reference",
            "no drone knows the reference: set `knows_reference = true` on at least one (delta_i = 1)",
        );
    }

    // Obstacles.
    let mut obstacles = Vec::with_capacity(raw.obstacle.len());
    for (k, so) in raw.obstacle.iter().enumerate() {
        if let Some(kind) = obstacle_kind(p, so, k, &mut claim_uri) {
            obstacles.push(Obstacle {
                name: so.get_ref().name.get_ref().clone(),
                kind,
            });
        }
    }

    // Per-pair zone overrides.
    let mut overrides: Vec<(usize, usize, Zones)> = Vec::new();
    let mut seen_pairs = HashSet::new();
    for (k, sp) in law.pair.iter().enumerate() {
        let pair = sp.get_ref();
        let key = format!("law.pair[{k}]");
        let Some((a, b)) = two_names(p, &pair.between, &format!("{key}.between"), &index) else {
            continue;
        };
        if a >= n && b >= n {
            p.at(
                span(&pair.between),
                format!("{key}.between"),
                "names two obstacles: a pair needs at least one drone",
            );
            continue;
        }
        if !seen_pairs.insert((a.min(b), a.max(b))) {
            p.at(
                span(&pair.between),
                format!("{key}.between"),
                "this pair already has an override",
            );
            continue;
        }
        let keys = pair_zones(pair);
        if !keys.any() {
            p.at(span(sp), &key, "sets none of d_r, d_c, mu, lambda");
        }
        for (i, j) in [(a, b), (b, a)] {
            if i < n && i < drones.len() {
                let z = keys.apply(drones[i].zones);
                if default_ok {
                    check_zones(
                        p,
                        &z,
                        &keys,
                        &key,
                        span(sp),
                        &format!("drone `{}`", drones[i].name),
                    );
                }
                overrides.push((i, j, z));
            }
        }
    }

    // [graph].
    let (graph_kind, graph) = graph(p, &raw, &index, n);
    if let Some(g) = &graph {
        let comps = g.components();
        if n > 0 && comps.len() > 1 {
            let names: Vec<String> = comps
                .iter()
                .map(|c| {
                    let members: Vec<&str> = c.iter().map(|&i| drones[i].name.as_str()).collect();
                    format!("{{{}}}", members.join(", "))
                })
                .collect();
            p.at(
                span(&raw.graph),
                "graph",
                format!(
                    "the graph is not connected: {} parts {} cannot reach each other",
                    comps.len(),
                    names.join(" and ")
                ),
            );
        }
    }

    // [formation].
    let shape = formation(p, raw.formation.as_ref());

    // [phases].
    let ph = &raw.phases;
    let to = ph.takeoff.get_ref();
    let takeoff = Takeoff {
        height: positive(p, &to.height, "phases.takeoff.height"),
        duration: positive(p, &to.duration, "phases.takeoff.duration"),
    };
    let land = Land {
        duration: positive(p, &ph.land.get_ref().duration, "phases.land.duration"),
    };
    let lp = ph.law.get_ref();
    let rate_hz = match &lp.rate_hz {
        Some(r) => {
            let v = *r.get_ref();
            if !(v.is_finite() && v > 0.0 && v <= 1000.0) {
                p.at(
                    span(r),
                    "phases.law.rate_hz",
                    format!("must be above 0 and at most 1000 Hz, got {v}"),
                );
            }
            v
        }
        None => DEFAULT_RATE_HZ,
    };
    let start = finite3(p, &lp.start, "phases.law.start");
    let reference = reference(p, start, &lp.legs);

    let safety = safety(p, raw.safety.as_ref());
    let station = station(p, raw.station.as_ref());
    let separation = separation(p, raw.separation.as_ref());
    let radios = radios(p, raw.radio.as_ref(), &used_dongles(&drones, &obstacles));

    let name = match raw.mission.as_ref().and_then(|m| m.name.as_ref()) {
        Some(s) if valid_name(s.get_ref()) => s.get_ref().clone(),
        Some(s) => {
            p.at(
                span(s),
                "mission.name",
                format!(
                    "`{}` is not a name: use letters, digits, `_`, `-` or `.`",
                    s.get_ref()
                ),
            );
            String::new()
        }
        None => path.file_stem().map_or_else(
            || "mission".to_string(),
            |s| s.to_string_lossy().into_owned(),
        ),
    };

    if !p.is_empty() {
        return None;
    }
    let (graph, reference, shape) = (graph?, reference?, shape?);
    let mut zones = ZoneTable::new(drones.iter().map(|d| d.zones).collect()).ok()?;
    for (i, j, z) in overrides {
        zones.set_directed(i, j, z).ok()?;
    }
    let law = FormationLaw::new(LawSpec {
        graph,
        knows_reference: drones.iter().map(|d| d.knows_reference).collect(),
        offsets: drones.iter().map(|d| d.offset).collect(),
        shape,
        reference,
        zones,
        gains,
        obstacles: obstacles.len(),
    });
    let law = match law {
        Ok(l) => l,
        Err(e) => {
            p.at(None, "", e.to_string());
            return None;
        }
    };
    Some(Mission {
        path: path.to_path_buf(),
        text: text.to_string(),
        name,
        description: raw.mission.and_then(|m| m.description),
        drones,
        obstacles,
        graph_kind,
        law,
        rate_hz,
        takeoff,
        land,
        safety,
        station,
        separation,
        radios,
    })
}

fn dongle_kind(p: &mut Problems, v: &Spanned<String>, key: &str) -> Option<DongleKind> {
    let kind = DongleKind::from_name(v.get_ref());
    if kind.is_none() {
        let names: Vec<String> = DongleKind::ALL
            .iter()
            .map(|k| format!("\"{}\"", k.name()))
            .collect();
        p.at(
            span(v),
            key,
            format!(
                "unknown Crazyradio kind \"{}\": expected {}",
                v.get_ref(),
                names.join(", ")
            ),
        );
    }
    kind
}

/// The dongles the Crazyflies of `drones` and `obstacles` are on.
fn used_dongles(drones: &[Drone], obstacles: &[Obstacle]) -> HashSet<u8> {
    drones
        .iter()
        .map(|d| &d.uri)
        .chain(obstacles.iter().filter_map(|o| match &o.kind {
            ObstacleKind::Drone { uri, .. } => Some(uri),
            _ => None,
        }))
        .filter_map(|u| match u {
            LinkUri::Radio(a) | LinkUri::Sim(a) => Some(a.dongle),
            LinkUri::Udp { .. } => None,
        })
        .collect()
}

fn radios(
    p: &mut Problems,
    t: Option<&Spanned<super::file::RadioTable>>,
    used: &HashSet<u8>,
) -> Radios {
    let mut out = Radios::default();
    let Some(rt) = t else { return out };
    let r = rt.get_ref();
    if let Some(k) = &r.kind
        && let Some(kind) = dongle_kind(p, k, "radio.kind")
    {
        out.kind = kind;
    }
    for (index, v) in r.dongle.iter().flatten() {
        let key = format!("radio.dongle.{index}");
        let Some(n) = index.parse::<u8>().ok().filter(|n| n.to_string() == *index) else {
            p.at(
                span(v),
                key.as_str(),
                format!("`{index}` is not a dongle index: use 0 to 255, as in radio://0/..."),
            );
            continue;
        };
        if !used.contains(&n) {
            p.at(
                span(v),
                key.as_str(),
                format!("no Crazyflie of the mission is on dongle {n} (radio://{n}/...)"),
            );
            continue;
        }
        if let Some(kind) = dongle_kind(p, v, &key) {
            out.dongles.insert(n, kind);
        }
    }
    out
}

fn separation(p: &mut Problems, t: Option<&Spanned<SeparationTable>>) -> Separation {
    let mut out = Separation::default();
    let Some(st) = t else { return out };
    let s = st.get_ref();
    if let Some(m) = &s.mode {
        match FilterMode::parse(m.get_ref()) {
            Some(mode) => out.mode = mode,
            None => p.at(
                span(m),
                "separation.mode",
                format!(
                    "unknown mode \"{}\": expected \"centralised\", \"decentralised\" or \"off\"",
                    m.get_ref()
                ),
            ),
        }
    }
    if let Some(v) = &s.min_distance {
        out.min_distance = positive(p, v, "separation.min_distance");
    }
    if let Some(v) = &s.max_acceleration {
        // The filter's per-axis box, which must hold the braking in every direction, fits
        // inside the airframe's 6 m/s^2 horizontal disc.
        let most = max_braking();
        out.max_acceleration = within(
            p,
            v,
            "separation.max_acceleration",
            |x| x > 0.0 && x <= most,
            format!(
                "must be above 0 and at most {most} m/s^2 (the per-axis box must fit inside the \
                 airframe's 6 m/s^2 horizontal limit: 6/sqrt(2))"
            ),
        );
    }
    if let Some(v) = &s.max_speed {
        out.max_speed = Some(positive(p, v, "separation.max_speed"));
    }
    if let Some(v) = &s.latency {
        out.latency = within(
            p,
            v,
            "separation.latency",
            |x| (0.0..=MAX_SEPARATION_LATENCY).contains(&x),
            format!("must be at least 0 and at most {MAX_SEPARATION_LATENCY} s"),
        );
    }
    if let Some(v) = &s.z_scale {
        out.z_scale = within(
            p,
            v,
            "separation.z_scale",
            |x| x > 0.0 && x <= MAX_Z_SCALE,
            format!("must be above 0 and at most {MAX_Z_SCALE}"),
        );
    }
    if let Some(v) = &s.margin {
        let x = *v.get_ref();
        let min = out.min_distance;
        if !(x.is_finite() && x >= 0.0) {
            p.at(
                span(v),
                "separation.margin",
                format!("must be a number at least 0, got {x}"),
            );
        } else if min.is_finite() && min > 0.0 && x >= min {
            let whence = if s.min_distance.is_some() {
                ""
            } else {
                ", its default"
            };
            p.at(
                span(v),
                "separation.margin",
                format!("must be below min_distance ({min} m{whence}), got {x}"),
            );
        }
        out.margin = x;
    } else if let Some(v) = &s.min_distance {
        let (min, margin) = (out.min_distance, out.margin);
        if min.is_finite() && min > 0.0 && min <= margin {
            p.at(
                span(v),
                "separation.min_distance",
                format!("must be above margin ({margin} m, its default), got {min}"),
            );
        }
    }
    out
}

fn station(p: &mut Problems, t: Option<&Spanned<super::file::StationTable>>) -> Station {
    let mut out = Station::default();
    let Some(st) = t else { return out };
    let s = st.get_ref();
    if let Some(o) = &s.output {
        match o.get_ref().as_str() {
            "full-state" | "velocity" | "attitude" => out.output = Some(o.get_ref().clone()),
            other => p.at(
                span(o),
                "station.output",
                format!("unknown output mode \"{other}\": expected \"full-state\", \"velocity\" or \"attitude\""),
            ),
        }
    }
    if let Some(o) = &s.on_missing {
        match o.get_ref().as_str() {
            "abort" => out.on_missing = OnMissing::Abort,
            "fly-without" => out.on_missing = OnMissing::FlyWithout,
            other => p.at(
                span(o),
                "station.on_missing",
                format!("unknown action \"{other}\": expected \"abort\" or \"fly-without\""),
            ),
        }
    }
    out.connect_timeout = s
        .connect_timeout
        .as_ref()
        .map(|v| positive(p, v, "station.connect_timeout"));
    out.min_battery = s
        .min_battery
        .as_ref()
        .map(|v| positive(p, v, "station.min_battery"));
    for (name, v) in &s.params {
        let key = format!("station.params.\"{name}\"");
        let ok = name
            .split_once('.')
            .is_some_and(|(g, n)| valid_name(g) && valid_name(n));
        if !ok {
            p.at(
                span(v),
                key.as_str(),
                format!("`{name}` is not a parameter name (group.name)"),
            );
        }
        out.params.push((name.clone(), finite(p, v, &key)));
    }
    out
}

fn safety(p: &mut Problems, t: Option<&Spanned<super::file::SafetyTable>>) -> Safety {
    let mut out = Safety::default();
    let Some(st) = t else { return out };
    let s = st.get_ref();
    match (&s.geofence_min, &s.geofence_max) {
        (Some(lo), Some(hi)) => {
            let (a, b) = (
                finite3(p, lo, "safety.geofence_min"),
                finite3(p, hi, "safety.geofence_max"),
            );
            if (0..3).any(|k| a[k] >= b[k]) {
                p.at(
                    span(hi),
                    "safety.geofence_max",
                    "must be above geofence_min on every axis",
                );
            }
            out.geofence = Some((a, b));
        }
        (None, None) => {}
        (Some(one), None) | (None, Some(one)) => p.at(
            span(one),
            "safety.geofence",
            "give both geofence_min and geofence_max",
        ),
    }
    if let Some(a) = &s.on_breach {
        match a.get_ref().as_str() {
            "land-drone" => out.on_breach = BreachAction::LandDrone,
            "land-all" => out.on_breach = BreachAction::LandAll,
            other => p.at(
                span(a),
                "safety.on_breach",
                format!("unknown action \"{other}\": expected \"land-drone\" or \"land-all\""),
            ),
        }
    }
    if let Some(a) = &s.on_link_lost {
        match a.get_ref().as_str() {
            "obstacle" => out.on_link_lost = LinkLostAction::Obstacle,
            "land-all" => out.on_link_lost = LinkLostAction::LandAll,
            other => p.at(
                span(a),
                "safety.on_link_lost",
                format!("unknown action \"{other}\": expected \"obstacle\" or \"land-all\""),
            ),
        }
    }
    if let Some(v) = &s.max_sample_age {
        out.max_sample_age = positive(p, v, "safety.max_sample_age");
    }
    if let Some(v) = &s.max_variance {
        // The firmware's Kalman filter keeps every variance within [1e-6, 100] m^2
        // (kalman_core.c): a limit outside can never be crossed, or always is.
        out.max_variance = within(
            p,
            v,
            "safety.max_variance",
            |x| (1e-6..=100.0).contains(&x),
            "must be from 1e-6 to 100 m^2 (the firmware's Kalman filter keeps its variances within them)".into(),
        );
    }
    if let Some(v) = &s.land_battery {
        let x = *v.get_ref();
        // One cell (Crazyflie 2.x) to two (Bolt).
        if x.is_finite() && (2.5..=8.8).contains(&x) {
            out.land_battery = x;
        } else {
            p.at(
                span(v),
                "safety.land_battery",
                format!("{x} V is not a Crazyflie battery's voltage: expected 2.5 to 8.8 V"),
            );
        }
    }
    out.estop_keepalive = s.estop_keepalive.unwrap_or(false);
    out
}

type ClaimUri<'a> =
    dyn FnMut(&mut Problems, Option<LinkUri>, &Spanned<String>, &str, &str) -> Option<LinkUri> + 'a;

fn obstacle_kind(
    p: &mut Problems,
    so: &Spanned<ObstacleTable>,
    k: usize,
    claim_uri: &mut ClaimUri<'_>,
) -> Option<ObstacleKind> {
    let o = so.get_ref();
    let prefix = format!("obstacle[{k}]");
    let forbid = |p: &mut Problems, present: bool, field: &str, kind: &str| {
        if present {
            p.at(
                span(so),
                format!("{prefix}.{field}"),
                format!("`{field}` does not apply to an obstacle of kind \"{kind}\""),
            );
        }
    };
    match o.kind.get_ref().as_str() {
        "drone" => {
            forbid(p, o.position.is_some(), "position", "drone");
            let uri = match &o.uri {
                Some(s) => {
                    let u = link_uri(p, s, &format!("{prefix}.uri"));
                    claim_uri(p, u, s, &format!("{prefix}.uri"), o.name.get_ref())
                }
                None => {
                    p.at(
                        span(so),
                        format!("{prefix}.uri"),
                        "missing key (an obstacle drone needs its link)",
                    );
                    None
                }
            };
            let initial_position = match &o.initial_position {
                Some(s) => finite3(p, s, &format!("{prefix}.initial_position")),
                None => {
                    p.at(
                        span(so),
                        format!("{prefix}.initial_position"),
                        "missing key",
                    );
                    Vector3::zeros()
                }
            };
            Some(ObstacleKind::Drone {
                uri: uri?,
                initial_position,
                fly: o.fly.unwrap_or(true),
            })
        }
        "fixed" => {
            forbid(p, o.uri.is_some(), "uri", "fixed");
            forbid(p, o.initial_position.is_some(), "initial_position", "fixed");
            forbid(p, o.fly.is_some(), "fly", "fixed");
            match &o.position {
                Some(s) => Some(ObstacleKind::Fixed {
                    position: finite3(p, s, &format!("{prefix}.position")),
                }),
                None => {
                    p.at(span(so), format!("{prefix}.position"), "missing key");
                    None
                }
            }
        }
        other => {
            p.at(
                span(&o.kind),
                format!("{prefix}.kind"),
                format!("unknown obstacle kind \"{other}\": expected \"drone\" or \"fixed\""),
            );
            None
        }
    }
}

fn graph(
    p: &mut Problems,
    raw: &MissionFile,
    index: &HashMap<String, usize>,
    n: usize,
) -> (GraphKind, Option<Graph>) {
    let g = raw.graph.get_ref();
    let weight = g
        .weight
        .as_ref()
        .map_or(1.0, |w| positive(p, w, "graph.weight"));
    let kind = match g.kind.get_ref().as_str() {
        "complete" => GraphKind::Complete,
        "ring" => GraphKind::Ring,
        "explicit" => GraphKind::Explicit,
        other => {
            p.at(
                span(&g.kind),
                "graph.kind",
                format!("unknown graph kind \"{other}\": expected \"complete\", \"ring\" or \"explicit\""),
            );
            return (GraphKind::Complete, None);
        }
    };
    if kind != GraphKind::Explicit {
        if let Some(e) = g.edge.first() {
            p.at(
                span(e),
                "graph.edge",
                "edges are only for kind = \"explicit\"",
            );
        }
        let built = match kind {
            GraphKind::Complete => Graph::complete(n, weight),
            _ => Graph::ring(n, weight),
        };
        return (kind, built.ok());
    }
    if let Some(w) = &g.weight {
        p.at(
            span(w),
            "graph.weight",
            "an explicit graph gives each [[graph.edge]] its own weight",
        );
    }
    let mut edges = Vec::new();
    let mut seen = HashSet::new();
    for (k, se) in g.edge.iter().enumerate() {
        let e = se.get_ref();
        let key = format!("graph.edge[{k}]");
        let w = e
            .weight
            .as_ref()
            .map_or(1.0, |w| positive(p, w, &format!("{key}.weight")));
        let Some((a, b)) = two_names(p, &e.between, &format!("{key}.between"), index) else {
            continue;
        };
        if a >= n || b >= n {
            p.at(
                span(&e.between),
                format!("{key}.between"),
                "names an obstacle: the graph joins drones only",
            );
        } else if !seen.insert((a.min(b), a.max(b))) {
            p.at(
                span(&e.between),
                format!("{key}.between"),
                "this edge is given twice",
            );
        } else {
            edges.push((a, b, w));
        }
    }
    if g.edge.is_empty() && n > 1 {
        p.at(
            span(&raw.graph),
            "graph.edge",
            "an explicit graph needs [[graph.edge]] entries",
        );
    }
    (kind, Graph::from_edges(n, &edges).ok())
}

fn formation(p: &mut Problems, f: Option<&Spanned<FormationTable>>) -> Option<Shape> {
    let Some(sf) = f else {
        return Some(Shape::Constant);
    };
    let f = sf.get_ref();
    let forbid = |p: &mut Problems, present: bool, field: &str, shape: &str| {
        if present {
            p.at(
                span(sf),
                format!("formation.{field}"),
                format!("`{field}` does not apply to shape \"{shape}\""),
            );
        }
    };
    let need = |p: &mut Problems, v: &Option<Spanned<f64>>, field: &str| -> f64 {
        match v {
            Some(s) => finite(p, s, &format!("formation.{field}")),
            None => {
                p.at(span(sf), format!("formation.{field}"), "missing key");
                0.0
            }
        }
    };
    let shape = match f.shape.get_ref().as_str() {
        "constant" => {
            forbid(p, f.rate_deg_s.is_some(), "rate_deg_s", "constant");
            forbid(p, f.axis.is_some(), "axis", "constant");
            forbid(p, f.amplitude.is_some(), "amplitude", "constant");
            forbid(p, f.period_s.is_some(), "period_s", "constant");
            Shape::Constant
        }
        "rotating" => {
            forbid(p, f.amplitude.is_some(), "amplitude", "rotating");
            forbid(p, f.period_s.is_some(), "period_s", "rotating");
            Shape::Rotating {
                rate_deg_s: need(p, &f.rate_deg_s, "rate_deg_s"),
                axis: f.axis.as_ref().map_or([0.0, 0.0, 1.0], |a| a.get_ref().0),
            }
        }
        "scaling" => {
            forbid(p, f.rate_deg_s.is_some(), "rate_deg_s", "scaling");
            forbid(p, f.axis.is_some(), "axis", "scaling");
            Shape::Scaling {
                amplitude: need(p, &f.amplitude, "amplitude"),
                period_s: need(p, &f.period_s, "period_s"),
            }
        }
        other => {
            p.at(
                span(&f.shape),
                "formation.shape",
                format!(
                    "unknown shape \"{other}\": expected \"constant\", \"rotating\" or \"scaling\""
                ),
            );
            return None;
        }
    };
    let problems = shape.problems();
    for message in &problems {
        let field = ["rate_deg_s", "axis", "amplitude", "period_s"]
            .into_iter()
            .find(|f| message.starts_with(f))
            .unwrap_or("shape");
        p.at(span(sf), format!("formation.{field}"), message.clone());
    }
    problems.is_empty().then_some(shape)
}

fn reference(
    p: &mut Problems,
    start: Vector3<f64>,
    legs: &Spanned<Vec<Spanned<LegTable>>>,
) -> Option<Reference> {
    let specs: Vec<LegSpec> = legs
        .get_ref()
        .iter()
        .map(|l| LegSpec {
            to: l.get_ref().to.map(|v| v.0),
            until: l.get_ref().until,
        })
        .collect();
    match Reference::new(start.into(), &specs) {
        Ok(r) => {
            for (k, (_, _, v)) in r.legs().enumerate() {
                if v.norm() > MAX_REFERENCE_SPEED {
                    p.at(
                        legs.get_ref().get(k).map(|l| l.span()),
                        format!("phases.law.legs[{k}]"),
                        format!(
                            "moves at {:.3} m/s, faster than {MAX_REFERENCE_SPEED} m/s",
                            v.norm()
                        ),
                    );
                    return None;
                }
            }
            Some(r)
        }
        Err(e) => {
            let (at, key) = match &e {
                ReferenceError::NoLegs => (span(legs), "phases.law.legs".to_string()),
                ReferenceError::NotIncreasing { leg, .. } | ReferenceError::NotFinite { leg } => (
                    legs.get_ref().get(*leg).map(|l| l.span()),
                    format!("phases.law.legs[{leg}]"),
                ),
            };
            p.at(at, key, e.to_string());
            None
        }
    }
}
