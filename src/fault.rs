//! `--fault SPEC`: faults on demand for `cfbridge sim` and `cfbridge sim-server`, times in
//! seconds of the law phase. Pure: a spec is parsed ([`FaultSpec`]), then resolved against the
//! mission's Crazyflies ([`Faults::resolve`]) into the simulated radio's loss and latency, the
//! world's schedule ([`cfbridge_sim::link::World::schedule`]) and, for `sim`, a stall of the
//! ground station's own loop.
//!
//! | spec | what happens |
//! |---|---|
//! | `loss=P` | each radio attempt (packet or acknowledgement) lost with probability P, retried by the dongle |
//! | `latency=MS` | every packet MS milliseconds later each way between the station and the dongle |
//! | `link-drop=NAME@T` | NAME stops answering for good at T |
//! | `stall=NAME@T+D` | NAME answers nothing from T for D seconds |
//! | `reboot=NAME@T` | NAME's firmware restarts at T (its motors stop: it falls) |
//! | `battery-sag=NAME@T` | NAME's battery sags to 3.1 V at T |
//! | `positioning-dropout=NAME@T+D` | the positioning system loses NAME from T for D seconds: its estimate drifts, its variance grows |
//! | `station-stall=T+D` | the ground station's loop blocked from T for D seconds (`sim` only) |

use std::str::FromStr;

use cfbridge_sim::link::{Fault, RadioModel};

use crate::mission::Mission;

/// The specs, for the error of an unknown one.
const KNOWN: &str = "loss=P, latency=MS, link-drop=NAME@T, stall=NAME@T+D, reboot=NAME@T, battery-sag=NAME@T, positioning-dropout=NAME@T+D, station-stall=T+D";

/// One `--fault` as written.
#[derive(Debug, Clone, PartialEq)]
pub enum FaultSpec {
    /// `loss=P`.
    Loss(f64),
    /// `latency=MS`, ms.
    Latency(f64),
    /// A fault of one Crazyflie at `t_s` of the law phase.
    Drone {
        /// The Crazyflie's name.
        name: String,
        /// Seconds of the law phase.
        t_s: f64,
        /// What happens.
        fault: Fault,
    },
    /// `station-stall=T+D`.
    StationStall {
        /// Seconds of the law phase.
        t_s: f64,
        /// How long, s.
        d_s: f64,
    },
}

/// Why a `--fault` cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// Not a fault cfbridge knows.
    #[error("--fault {spec}: unknown fault `{kind}`: expected one of {KNOWN}")]
    Unknown {
        /// The spec.
        spec: String,
        /// Its kind, as written.
        kind: String,
    },
    /// A known fault written wrong.
    #[error("--fault {spec}: {why}")]
    Bad {
        /// The spec.
        spec: String,
        /// What is wrong.
        why: String,
    },
    /// A Crazyflie the mission does not have.
    #[error("--fault {spec}: the mission has no Crazyflie `{name}` (it has {names})")]
    UnknownDrone {
        /// The spec.
        spec: String,
        /// The name given.
        name: String,
        /// The mission's Crazyflies.
        names: String,
    },
    /// A fault this command cannot make.
    #[error("--fault {spec}: {why}")]
    NotHere {
        /// The spec.
        spec: String,
        /// Why not.
        why: String,
    },
}

fn bad(spec: &str, why: impl Into<String>) -> FaultError {
    FaultError::Bad {
        spec: spec.to_string(),
        why: why.into(),
    }
}

/// Longest time a fault may name, s (an hour: far beyond any mission).
const MAX_S: f64 = 3600.0;

/// Largest extra latency, ms: beyond, every sample is stale before it arrives.
const MAX_LATENCY_MS: f64 = 100.0;

/// A number of seconds from 0 to [`MAX_S`], named `what`.
fn seconds(spec: &str, text: &str, what: &str) -> Result<f64, FaultError> {
    match text.trim().parse::<f64>() {
        Ok(v) if (0.0..=MAX_S).contains(&v) => Ok(v),
        _ => Err(bad(
            spec,
            format!("{what} must be a number of seconds from 0 to {MAX_S}, got `{text}`"),
        )),
    }
}

/// `NAME@T` into (name, T).
fn name_at<'a>(spec: &str, rest: &'a str) -> Result<(&'a str, &'a str), FaultError> {
    match rest.split_once('@') {
        Some((name, t)) if !name.trim().is_empty() => Ok((name.trim(), t)),
        _ => Err(bad(
            spec,
            "expected NAME@T (a Crazyflie's name, then @ and a time)",
        )),
    }
}

/// `T+D` into (T, D).
fn start_and_duration(spec: &str, text: &str) -> Result<(f64, f64), FaultError> {
    let Some((t, d)) = text.rsplit_once('+') else {
        return Err(bad(
            spec,
            "expected T+D (a time, then + and a duration, in s)",
        ));
    };
    let (t, d) = (seconds(spec, t, "T")?, seconds(spec, d, "D")?);
    if d == 0.0 {
        return Err(bad(spec, "D must be above 0"));
    }
    Ok((t, d))
}

impl FromStr for FaultSpec {
    type Err = FaultError;

    fn from_str(spec: &str) -> Result<FaultSpec, FaultError> {
        let Some((kind, rest)) = spec.split_once('=') else {
            return Err(FaultError::Unknown {
                spec: spec.to_string(),
                kind: spec.to_string(),
            });
        };
        let drone = |fault: Fault, t: &str, name: &str| -> Result<FaultSpec, FaultError> {
            Ok(FaultSpec::Drone {
                name: name.to_string(),
                t_s: seconds(spec, t, "T")?,
                fault,
            })
        };
        match kind.trim() {
            "loss" => match rest.trim().parse::<f64>() {
                Ok(p) if (0.0..1.0).contains(&p) => Ok(FaultSpec::Loss(p)),
                _ => Err(bad(
                    spec,
                    format!("P must be a probability from 0 to below 1, got `{rest}`"),
                )),
            },
            "latency" => match rest.trim().parse::<f64>() {
                Ok(ms) if (0.0..=MAX_LATENCY_MS).contains(&ms) => Ok(FaultSpec::Latency(ms)),
                _ => Err(bad(
                    spec,
                    format!(
                        "MS must be a number of milliseconds from 0 to {MAX_LATENCY_MS}, got `{rest}`"
                    ),
                )),
            },
            "link-drop" => {
                let (name, t) = name_at(spec, rest)?;
                drone(Fault::LinkDrop, t, name)
            }
            "reboot" => {
                let (name, t) = name_at(spec, rest)?;
                drone(Fault::Reboot, t, name)
            }
            "battery-sag" => {
                let (name, t) = name_at(spec, rest)?;
                drone(Fault::BatterySag, t, name)
            }
            "stall" | "positioning-dropout" => {
                let (name, td) = name_at(spec, rest)?;
                let (t_s, d_s) = start_and_duration(spec, td)?;
                let fault = if kind.trim() == "stall" {
                    Fault::Stall { d_s }
                } else {
                    Fault::PositioningDropout { d_s }
                };
                Ok(FaultSpec::Drone {
                    name: name.to_string(),
                    t_s,
                    fault,
                })
            }
            "station-stall" => {
                let (t_s, d_s) = start_and_duration(spec, rest)?;
                Ok(FaultSpec::StationStall { t_s, d_s })
            }
            other => Err(FaultError::Unknown {
                spec: spec.to_string(),
                kind: other.to_string(),
            }),
        }
    }
}

impl std::fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FaultSpec::Loss(p) => write!(f, "loss={p}"),
            FaultSpec::Latency(ms) => write!(f, "latency={ms}"),
            FaultSpec::Drone { name, t_s, fault } => match fault {
                Fault::Stall { d_s } | Fault::PositioningDropout { d_s } => {
                    write!(f, "{}={name}@{t_s}+{d_s}", fault.name())
                }
                other => write!(f, "{}={name}@{t_s}", other.name()),
            },
            FaultSpec::StationStall { t_s, d_s } => write!(f, "station-stall={t_s}+{d_s}"),
        }
    }
}

/// A stall of the ground station's own loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationStall {
    /// Seconds of the law phase.
    pub t_s: f64,
    /// How long, s.
    pub d_s: f64,
}

/// The faults of a run, resolved against its mission.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Faults {
    /// The simulated radio's loss and latency.
    pub radio: RadioModel,
    /// Each Crazyflie's faults: (its index in [`Mission::crazyflies`], seconds of the law
    /// phase, fault).
    pub drones: Vec<(usize, f64, Fault)>,
    /// A stall of the station's loop (`sim` only).
    pub station_stall: Option<StationStall>,
}

impl Faults {
    /// `specs` against `mission`; `station` says whether the ground station runs in this
    /// process (`sim`; `sim-server` cannot stall a station it does not run).
    pub fn resolve(
        specs: &[FaultSpec],
        mission: &Mission,
        station: bool,
    ) -> Result<Faults, FaultError> {
        let crazyflies = mission.crazyflies();
        let mut out = Faults::default();
        let mut once = std::collections::HashSet::new();
        for spec in specs {
            let kind = match spec {
                FaultSpec::Loss(_) => Some("loss"),
                FaultSpec::Latency(_) => Some("latency"),
                FaultSpec::StationStall { .. } => Some("station-stall"),
                FaultSpec::Drone { .. } => None,
            };
            if let Some(kind) = kind
                && !once.insert(kind)
            {
                return Err(bad(
                    &spec.to_string(),
                    format!("`{kind}` is given more than once: give it once"),
                ));
            }
            match spec {
                FaultSpec::Loss(p) => out.radio.loss = *p,
                FaultSpec::Latency(ms) => out.radio.latency_us = (ms * 1000.0).round() as u64,
                FaultSpec::Drone { name, t_s, fault } => {
                    let Some(k) = crazyflies.iter().position(|c| c.name == *name) else {
                        let names: Vec<&str> = crazyflies.iter().map(|c| c.name.as_str()).collect();
                        return Err(FaultError::UnknownDrone {
                            spec: spec.to_string(),
                            name: name.clone(),
                            names: names.join(", "),
                        });
                    };
                    out.drones.push((k, *t_s, *fault));
                }
                FaultSpec::StationStall { t_s, d_s } => {
                    if !station {
                        return Err(FaultError::NotHere {
                            spec: spec.to_string(),
                            why: "the simulator cannot stall a ground station it does not run: give it to `cfbridge sim`".into(),
                        });
                    }
                    out.station_stall = Some(StationStall {
                        t_s: *t_s,
                        d_s: *d_s,
                    });
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<FaultSpec, FaultError> {
        s.parse()
    }

    fn paper() -> Mission {
        Mission::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml")).unwrap()
    }

    #[test]
    fn every_spec_of_the_issue_parses_and_prints_back() {
        for s in [
            "loss=0.05",
            "latency=30",
            "link-drop=cf1@2.5",
            "stall=cf2@1+0.8",
            "reboot=cf3@4",
            "battery-sag=cf4@0",
            "positioning-dropout=cf1@2+3",
            "station-stall=3+0.3",
        ] {
            let spec = parse(s).unwrap();
            assert_eq!(spec.to_string(), s);
        }
        assert_eq!(
            parse("stall=cf2@1+0.8").unwrap(),
            FaultSpec::Drone {
                name: "cf2".into(),
                t_s: 1.0,
                fault: Fault::Stall { d_s: 0.8 }
            }
        );
    }

    #[test]
    fn a_bad_spec_is_named_with_what_is_wrong() {
        let e = |s: &str| parse(s).unwrap_err().to_string();
        assert!(
            e("wind=3").contains("unknown fault `wind`"),
            "{}",
            e("wind=3")
        );
        assert!(e("reboot").contains("unknown fault `reboot`"));
        assert!(e("loss=1.5").contains("--fault loss=1.5: P must be a probability"));
        assert!(e("loss=x").contains("P must be"));
        assert!(e("latency=-1").contains("MS must be"));
        assert!(e("latency=1000").contains("from 0 to 100"));
        assert!(e("station-stall=1+1e20").contains("D must be"));
        assert!(e("reboot=cf1@4000").contains("from 0 to 3600"));
        assert!(e("latency=nan").contains("MS must be"));
        assert!(e("reboot=cf1").contains("expected NAME@T"));
        assert!(e("reboot=@2").contains("expected NAME@T"));
        assert!(e("reboot=cf1@-2").contains("T must be"));
        assert!(e("reboot=cf1@inf").contains("T must be"));
        assert!(e("stall=cf1@2").contains("expected T+D"));
        assert!(e("stall=cf1@2+0").contains("D must be above 0"));
        assert!(e("station-stall=2+x").contains("D must be"));
    }

    #[test]
    fn specs_resolve_against_the_mission() {
        let m = paper();
        let specs: Vec<FaultSpec> = [
            "loss=0.2",
            "latency=10",
            "reboot=ob@3",
            "station-stall=1+0.5",
        ]
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
        let f = Faults::resolve(&specs, &m, true).unwrap();
        assert_eq!(f.radio.loss, 0.2);
        assert_eq!(f.radio.latency_us, 10_000);
        let ob = m.crazyflies().iter().position(|c| c.name == "ob").unwrap();
        assert_eq!(f.drones, [(ob, 3.0, Fault::Reboot)]);
        assert_eq!(f.station_stall, Some(StationStall { t_s: 1.0, d_s: 0.5 }));
        let twice: Vec<FaultSpec> = ["loss=0.1", "loss=0.2"]
            .iter()
            .map(|s| s.parse().unwrap())
            .collect();
        let e = Faults::resolve(&twice, &m, true).unwrap_err().to_string();
        assert!(e.contains("more than once"), "{e}");
        let e = Faults::resolve(&specs, &m, false).unwrap_err().to_string();
        assert!(
            e.contains("station-stall=1+0.5") && e.contains("cfbridge sim"),
            "{e}"
        );
        let nobody = ["reboot=cf9@1".parse().unwrap()];
        let e = Faults::resolve(&nobody, &m, true).unwrap_err().to_string();
        assert!(
            e.contains("no Crazyflie `cf9`") && e.contains("cf1, cf2, cf3, cf4, ob"),
            "{e}"
        );
    }
}
