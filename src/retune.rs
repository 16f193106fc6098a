//! `cfbridge replay --set KEY=VALUE`: a recorded flight with changed mission parameters, for
//! tuning gains offline on real flight data. Two answers, both pure functions of the
//! recording:
//!
//! - **Commands**: the changed law on every recorded input (states, obstacles, who flew),
//!   compared with the recorded commands: how many ticks change, by how much, where first.
//! - **Metrics**: the recorded inputs only hold for the recorded commands, so the changed law
//!   is flown again, closed loop, on the paper's double integrator from the recorded
//!   law-phase start (obstacles and agents that were not flying follow their recorded
//!   positions), once with the recorded mission and once with the changed one. The two
//!   re-flights differ only in the parameters, so their metrics show what the change does.

use std::path::{Path, PathBuf};

use cfbridge_sim::physics::point_mass::PointMass;
use serde::Serialize;

use crate::flight_log::FlightLog;
use crate::law::{Command, DroneState, Snapshot, Workspace};
use crate::metrics::FlightMetrics;
use crate::mission::Mission;
use crate::separation::Stage;
use crate::station::output::AccelLimits;

/// Why a `--set` could not be applied.
#[derive(Debug, thiserror::Error)]
pub enum RetuneError {
    /// Not of the form KEY=VALUE with a TOML value.
    #[error("--set {given}: {detail}")]
    Syntax {
        /// What was given.
        given: String,
        /// What is wrong.
        detail: String,
    },
    /// The key does not lead anywhere in the recorded mission.
    #[error("{}: the recorded mission: --set {given}: {detail}", path.display())]
    Key {
        /// The recording.
        path: PathBuf,
        /// What was given.
        given: String,
        /// What is wrong.
        detail: String,
    },
    /// The changed mission does not validate.
    #[error("{}: the recorded mission with {sets}: {detail}", path.display())]
    Mission {
        /// The recording.
        path: PathBuf,
        /// The overrides, as given.
        sets: String,
        /// The problems, each naming its key.
        detail: String,
    },
    /// The change does not fit the recorded inputs (another number of drones or obstacles).
    #[error("{}: {sets}: {detail}", path.display())]
    Shape {
        /// The recording.
        path: PathBuf,
        /// The overrides, as given.
        sets: String,
        /// What does not fit.
        detail: String,
    },
    /// The recording has no law tick.
    #[error("{}: the recording has no law tick to replay", path.display())]
    Empty {
        /// The recording.
        path: PathBuf,
    },
}

/// One `--set KEY=VALUE`.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// As given on the command line.
    pub given: String,
    /// The key's path: table keys and array indices (`drone[1].offset`).
    path: Vec<Segment>,
    /// The value.
    value: toml::Value,
}

#[derive(Debug, Clone, PartialEq)]
enum Segment {
    Key(String),
    Index(usize),
}

impl std::str::FromStr for Override {
    type Err = RetuneError;

    /// `law.mu=1.0`, `graph.kind="ring"`, `drone[0].initial_position=[-2.0, -0.4, 0.0]`;
    /// a value that is not TOML is taken as a string (`station.output=velocity`).
    fn from_str(given: &str) -> Result<Self, RetuneError> {
        let syntax = |detail: &str| RetuneError::Syntax {
            given: given.to_string(),
            detail: detail.to_string(),
        };
        let (key, value) = given
            .split_once('=')
            .ok_or_else(|| syntax("expected KEY=VALUE, e.g. law.mu=1.0"))?;
        let (key, value) = (key.trim(), value.trim());
        let mut path = Vec::new();
        for part in key.split('.') {
            let (name, mut rest) = match part.find('[') {
                Some(k) => (&part[..k], &part[k..]),
                None => (part, ""),
            };
            if name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(syntax(&format!("`{part}` is not a mission key")));
            }
            path.push(Segment::Key(name.to_string()));
            while !rest.is_empty() {
                let close = rest
                    .find(']')
                    .ok_or_else(|| syntax(&format!("`{part}`: unclosed [")))?;
                let index = rest[1..close]
                    .parse()
                    .map_err(|_| syntax(&format!("`{part}`: the index is not a number")))?;
                path.push(Segment::Index(index));
                rest = &rest[close + 1..];
                if !rest.is_empty() && !rest.starts_with('[') {
                    return Err(syntax(&format!("`{part}` is not a mission key")));
                }
            }
        }
        let value = if value.is_empty() {
            return Err(syntax("no value after ="));
        } else {
            match toml::from_str::<toml::Table>(&format!("v = {value}")) {
                Ok(mut t) => t.remove("v").ok_or_else(|| syntax("no value"))?,
                Err(_) => toml::Value::String(value.to_string()),
            }
        };
        Ok(Override {
            given: given.to_string(),
            path,
            value,
        })
    }
}

fn describe(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "a boolean",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

impl Override {
    /// Sets the value in the mission document `root`; a missing last key is added (the
    /// mission check then says whether the mission knows it).
    /// `path` is the recording, for errors.
    fn apply_value(&self, path: &Path, root: &mut toml::Value) -> Result<(), RetuneError> {
        let key_err = |detail: String| RetuneError::Key {
            path: path.to_path_buf(),
            given: self.given.clone(),
            detail,
        };
        let mut here = String::new();
        let mut node = root;
        let last = self.path.len().saturating_sub(1);
        for (k, seg) in self.path.iter().enumerate() {
            let kind = describe(node);
            match seg {
                Segment::Key(name) => {
                    let toml::Value::Table(t) = node else {
                        return Err(key_err(format!(
                            "`{here}` is {kind}, it has no key `{name}`"
                        )));
                    };
                    if !here.is_empty() {
                        here.push('.');
                    }
                    here.push_str(name);
                    if k == last {
                        t.insert(name.clone(), self.value.clone());
                        return Ok(());
                    }
                    if !t.contains_key(name) {
                        if matches!(self.path[k + 1], Segment::Index(_)) {
                            return Err(key_err(format!("the mission has no `{here}`")));
                        }
                        t.insert(name.clone(), toml::Value::Table(toml::Table::new()));
                    }
                    node = t
                        .get_mut(name)
                        .ok_or_else(|| key_err(format!("the mission has no `{here}`")))?;
                }
                Segment::Index(i) => {
                    let toml::Value::Array(a) = node else {
                        return Err(key_err(format!("`{here}` is {kind}, not an array")));
                    };
                    let len = a.len();
                    here.push_str(&format!("[{i}]"));
                    let Some(item) = a.get_mut(*i) else {
                        return Err(key_err(format!(
                            "`{here}`: the mission has {len} of them, numbered from 0"
                        )));
                    };
                    if k == last {
                        *item = self.value.clone();
                        return Ok(());
                    }
                    node = item;
                }
            }
        }
        Ok(())
    }
}

/// The recorded mission text with `sets` applied, and the mission it gives.
pub fn changed_mission(log: &FlightLog, sets: &[Override]) -> Result<Mission, RetuneError> {
    let given = sets_text(sets);
    let mut doc: toml::Table =
        toml::from_str(&log.mission.text).map_err(|e| RetuneError::Mission {
            path: log.path.clone(),
            sets: given.clone(),
            detail: format!("the recorded mission is not TOML: {e}"),
        })?;
    for s in sets {
        let mut root = toml::Value::Table(std::mem::take(&mut doc));
        s.apply_value(&log.path, &mut root)?;
        if let toml::Value::Table(t) = root {
            doc = t;
        }
    }
    let text = toml::to_string(&doc).map_err(|e| RetuneError::Mission {
        path: log.path.clone(),
        sets: given.clone(),
        detail: e.to_string(),
    })?;
    let mission = Mission::parse(&text, &log.mission.path).map_err(|e| RetuneError::Mission {
        path: log.path.clone(),
        sets: given.clone(),
        detail: e
            .problems()
            .iter()
            .map(|p| {
                if p.key.is_empty() {
                    p.message.clone()
                } else {
                    format!("`{}`: {}", p.key, p.message)
                }
            })
            .collect::<Vec<_>>()
            .join("; "),
    })?;
    let (law, old) = (&mission.law, &log.mission.law);
    if law.drones() != old.drones() || law.obstacles() != old.obstacles() {
        return Err(RetuneError::Shape {
            path: log.path.clone(),
            sets: given,
            detail: format!(
                "the changed mission has {} drones and {} obstacles, the recording {} and {}",
                law.drones(),
                law.obstacles(),
                old.drones(),
                old.obstacles()
            ),
        });
    }
    Ok(mission)
}

fn sets_text(sets: &[Override]) -> String {
    sets.iter()
        .map(|s| format!("--set {}", s.given))
        .collect::<Vec<_>>()
        .join(" ")
}

/// How the changed law's commands differ from the recorded ones, on the recorded inputs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CommandChange {
    /// Ticks compared.
    pub ticks: usize,
    /// Ticks at which some flying agent's u differs.
    pub ticks_changed: usize,
    /// The first: (tick, law time s, drone).
    pub first: Option<(usize, f64, String)>,
    /// Largest |u_new - u_recorded| over flying agents and ticks, m/s^2.
    pub max_change_mps2: f64,
    /// Where: (tick, law time s, drone).
    pub max_at: Option<(usize, f64, String)>,
    /// Mean |u_new - u_recorded| over flying agents and ticks, m/s^2.
    pub mean_change_mps2: f64,
}

/// Most law ticks a re-flight runs (a day at 100 Hz would be 8.6 M).
const MAX_STEPS: usize = 10_000_000;

/// What `--set` changes.
#[derive(Debug, Clone, Serialize)]
pub struct Retune {
    /// The overrides, as given.
    pub set: Vec<String>,
    /// Whether the change reaches the law, its rate or the separation filter (which also
    /// reads the geofence; the other `safety.*` keys do not).
    pub law_changed: bool,
    /// The changed law on the recorded inputs.
    pub commands: CommandChange,
    /// Law time re-flown, s.
    pub reflown_s: f64,
    /// The recorded flight's metrics.
    pub recorded: FlightMetrics,
    /// Re-flown on the double integrator with the recorded mission.
    pub reflown: FlightMetrics,
    /// Re-flown on the double integrator with the changed mission.
    pub reflown_with_set: FlightMetrics,
}

/// The open-loop comparison: `mission`'s law on every recorded input.
fn compare_commands(log: &FlightLog, mission: &Mission) -> CommandChange {
    let law = &mission.law;
    let (mut ws, mut out) = (Workspace::new(), Vec::<Command>::new());
    let mut stage = Stage::new(mission.separation, mission.safety.geofence);
    let mut c = CommandChange {
        ticks: 0,
        ticks_changed: 0,
        first: None,
        max_change_mps2: 0.0,
        max_at: None,
        mean_change_mps2: 0.0,
    };
    let (mut sum, mut count) = (0.0, 0usize);
    for (k, tick) in log.ticks.iter().enumerate() {
        let snap = Snapshot {
            t: tick.t,
            drones: &tick.states,
            obstacles: &tick.obstacles,
        };
        if law
            .inputs_active(&snap, &tick.active, &mut ws, &mut out)
            .is_err()
        {
            continue;
        }
        c.ticks += 1;
        let mut changed = false;
        let filtered = tick.filter(&mut stage, law, &out);
        for (i, (new, old)) in filtered.u.iter().zip(&tick.commands).enumerate() {
            if !tick.active.get(i).copied().unwrap_or(true) {
                continue;
            }
            let (sent, _) = AccelLimits::default().apply(new);
            let d = (sent - old.u).norm();
            sum += d;
            count += 1;
            if d > 0.0 {
                changed = true;
                if c.first.is_none() {
                    c.first = Some((k, tick.t, log.names[i].clone()));
                }
            }
            if d > c.max_change_mps2 {
                c.max_change_mps2 = d;
                c.max_at = Some((k, tick.t, log.names[i].clone()));
            }
        }
        c.ticks_changed += usize::from(changed);
    }
    c.mean_change_mps2 = if count > 0 { sum / count as f64 } else { 0.0 };
    c
}

/// `mission`'s law flown on point masses from the recording's first law tick, for the
/// recorded law time; obstacles, and agents not flying at a tick, follow the recording.
/// Accelerations are clipped to the station's default limits, as a flight's are.
pub fn reflow(log: &FlightLog, mission: &Mission) -> (FlightMetrics, f64) {
    let law = &mission.law;
    let mut metrics = FlightMetrics::new(law, &log.names);
    let Some(first) = log.ticks.first() else {
        return (metrics, 0.0);
    };
    let t0 = first.t;
    let t_end = log.ticks.last().map_or(t0, |t| t.t);
    let dt = 1.0 / mission.rate_hz;
    let dt_rec = log.dt();
    let mut bodies: Vec<PointMass> = first
        .states
        .iter()
        .map(|s| {
            let mut b = PointMass::at_rest(s.p);
            b.v = s.v;
            b
        })
        .collect();
    let (mut ws, mut out) = (Workspace::new(), Vec::<Command>::new());
    let mut states: Vec<DroneState> = Vec::with_capacity(bodies.len());
    let limits = AccelLimits::default();
    let mut stage = Stage::new(mission.separation, mission.safety.geofence);
    // Bounded: the recorded law times lie inside the law phase, and retune() refuses a rate
    // that would take more than MAX_STEPS.
    let steps = ((t_end - t0) / dt + 1e-9).floor() as usize;
    for k in 0..=steps {
        let t = t0 + k as f64 * dt;
        let rec = &log.ticks[(((t - t0) / dt_rec).round() as usize).min(log.ticks.len() - 1)];
        for (i, b) in bodies.iter_mut().enumerate() {
            if !rec.active[i] {
                b.p = rec.states[i].p;
                b.v = rec.states[i].v;
            }
        }
        states.clear();
        states.extend(bodies.iter().map(|b| DroneState { p: b.p, v: b.v }));
        metrics.observe(law, t, &states, &rec.obstacles, &rec.active);
        let snap = Snapshot {
            t,
            drones: &states,
            obstacles: &rec.obstacles,
        };
        if law
            .inputs_active(&snap, &rec.active, &mut ws, &mut out)
            .is_err()
        {
            break;
        }
        let filtered = stage.run(
            law,
            t,
            &states,
            &rec.active,
            &out,
            &rec.obstacles,
            &rec.obstacle_velocities,
            // The re-flown bodies are where they are.
            &[],
        );
        for (b, u) in bodies.iter_mut().zip(&filtered.u) {
            let (u, _) = limits.apply(u);
            b.step(&u, dt);
        }
    }
    (metrics, t_end - t0)
}

/// The recording at `log` with `sets` applied.
pub fn retune(log: &FlightLog, sets: &[Override]) -> Result<Retune, RetuneError> {
    if log.ticks.is_empty() {
        return Err(RetuneError::Empty {
            path: log.path.clone(),
        });
    }
    let changed = changed_mission(log, sets)?;
    let span = log.ticks.last().map_or(0.0, |t| t.t) - log.ticks[0].t;
    if span * changed.rate_hz > MAX_STEPS as f64 {
        return Err(RetuneError::Shape {
            path: log.path.clone(),
            sets: sets_text(sets),
            detail: format!(
                "{:.0} law ticks to re-fly {span:.1} s at {} Hz; at most {MAX_STEPS}",
                span * changed.rate_hz,
                changed.rate_hz
            ),
        });
    }
    let recorded = crate::report::report_of(log).metrics;
    let (reflown, reflown_s) = reflow(log, &log.mission);
    let (reflown_with_set, _) = reflow(log, &changed);
    Ok(Retune {
        set: sets.iter().map(|s| s.given.clone()).collect(),
        law_changed: changed.law != log.mission.law
            || changed.rate_hz != log.mission.rate_hz
            || changed.separation != log.mission.separation
            // The filter keeps the agents inside the geofence.
            || changed.safety.geofence != log.mission.safety.geofence,
        commands: compare_commands(log, &changed),
        reflown_s,
        recorded,
        reflown,
        reflown_with_set,
    })
}

/// Reads the recording at `path` and applies `sets`.
pub fn retune_file(path: &Path, sets: &[Override]) -> Result<Retune, crate::replay::ReplayError> {
    let log = FlightLog::load(path)?;
    retune(&log, sets).map_err(|e| crate::replay::ReplayError::Mission {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc() -> toml::Value {
        toml::Value::Table(
            toml::from_str(
                "[law]\nmu = 0.5\n[[drone]]\nname = \"cf1\"\ninitial_position = [0.0, 0.0, 0.0]\n",
            )
            .unwrap(),
        )
    }

    fn set(s: &str) -> Result<toml::Value, RetuneError> {
        let o: Override = s.parse()?;
        let mut d = doc();
        o.apply_value(Path::new("f.mcap"), &mut d)?;
        Ok(d)
    }

    #[test]
    fn values_are_toml_or_else_strings() {
        assert_eq!(
            set("law.mu=1.0").unwrap()["law"]["mu"].as_float(),
            Some(1.0)
        );
        assert_eq!(
            set("law.mu = 2").unwrap()["law"]["mu"].as_integer(),
            Some(2)
        );
        assert_eq!(
            set("station.output=velocity").unwrap()["station"]["output"].as_str(),
            Some("velocity")
        );
        assert_eq!(
            set("station.output=\"attitude\"").unwrap()["station"]["output"].as_str(),
            Some("attitude")
        );
        let d = set("drone[0].initial_position=[1, 2.5, 0]").unwrap();
        assert_eq!(
            d["drone"][0]["initial_position"].as_array().map(Vec::len),
            Some(3)
        );
        assert_eq!(
            set("drone[0].name=cf9").unwrap()["drone"][0]["name"].as_str(),
            Some("cf9")
        );
    }

    #[test]
    fn bad_keys_are_named() {
        let e = |s: &str| set(s).unwrap_err().to_string();
        assert!(
            e("law.mu").contains("expected KEY=VALUE"),
            "{}",
            e("law.mu")
        );
        assert!(e("law..mu=1").contains("is not a mission key"));
        assert!(e("law.mu=").contains("no value"));
        assert!(e("drone[x].name=1").contains("the index is not a number"));
        assert!(e("drone[0.name=1").contains("unclosed ["));
        assert!(e("drone[3].name=a").contains("`drone[3]`: the mission has 1 of them"));
        assert!(e("law.mu.x=1").contains("`law.mu` is a number, it has no key `x`"));
        assert!(e("law[0]=1").contains("`law` is a table, not an array"));
        assert!(e("obstacle[0].name=a").contains("the mission has no `obstacle`"));
    }
}
