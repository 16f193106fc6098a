//! `cfbridge sim MISSION --campaign`: the mission flown once per fault of a standard matrix,
//! in every output mode, in virtual time, each run judged by the simulator's truth (where the
//! bodies really were, not where the station believed them) and by what the station said.
//!
//! The matrix, per output mode: a clean run, whose closest pair gives the mission's worst
//! moment (the law time of its closest approach) and the drone to hurt (the first of that
//! pair); the radio at loss 5 % and 20 % and at latency 10 ms and 30 ms; and each drone fault
//! at the worst moment: link drop, a stall within crazyflie-link's 1 s timeout and one beyond
//! it, a firmware restart, a battery sag, a positioning dropout, and a stall of the station.
//!
//! A run is acceptable ([`judge`], pure) when no two bodies come closer than the separation
//! minimum (less [`PAIR_TOLERANCE_M`]), nobody leaves the geofence, every drone that flew ends
//! on the floor with its motors off and none is called airborne, every drone that fell has an
//! event of its own, a drone fault is said as an event naming that drone, and the exit status
//! is the one the README documents for it.

use std::collections::BTreeMap;
use std::sync::Arc;

use cfbridge_sim::link::{Fault, Truth, World};
use cfbridge_sim::vehicle::Model;
use serde::Serialize;

use crate::fault::{FaultError, FaultSpec, Faults};
use crate::mission::Mission;
use crate::sim_server::{SimServerError, simulate_with};
use crate::station::events::{EventKind, FinalState};
use crate::station::flight::{FlightError, FlightOptions, FlightSummary, fly};
use crate::station::output::OutputMode;
use crate::station::transport::Transport;
use crate::uri::LinkUri;

/// How far below the separation minimum two bodies may come, m (the separation issue's
/// acceptance: the filter keeps min_distance less 2 cm).
pub const PAIR_TOLERANCE_M: f64 = 0.02;

/// crazyflie-link's link timeout, s: a link without an acknowledgement this long is dead.
pub const LINK_TIMEOUT_S: f64 = 1.0;

/// A short stall of a drone's radio, s: within crazyflie-link's 1 s link timeout.
pub const SHORT_STALL_S: f64 = 0.8;

/// A long stall of a drone's radio, s: beyond the link timeout.
pub const LONG_STALL_S: f64 = 2.0;

/// How long the positioning system loses the drone, s.
pub const DROPOUT_S: f64 = 3.0;

/// How long the station's own loop stalls, s.
pub const STATION_STALL_S: f64 = 0.3;

/// Why a campaign could not run.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// A case's fault did not resolve against the mission.
    #[error("the campaign's fault `{spec}`: {source}")]
    Fault {
        /// The spec.
        spec: String,
        /// Why.
        source: FaultError,
    },
    /// The simulator could not start.
    #[error(transparent)]
    Sim(#[from] SimServerError),
    /// A flight failed outright.
    #[error("the campaign's run `{fault}` in {mode:?}: {source}")]
    Flight {
        /// The run's fault.
        fault: String,
        /// Its output mode.
        mode: OutputMode,
        /// Why.
        source: Box<FlightError>,
    },
}

/// One run of the matrix: its faults (none: the clean run) in one output mode.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// The faults.
    pub faults: Vec<FaultSpec>,
    /// The output mode.
    pub mode: OutputMode,
}

impl Case {
    /// Its name in the table: the faults as written, or "none".
    pub fn label(&self) -> String {
        if self.faults.is_empty() {
            return "none".into();
        }
        let f: Vec<String> = self.faults.iter().map(|f| f.to_string()).collect();
        f.join(" ")
    }

    /// The drone the fault hurts, if it hurts one.
    fn hurt(&self) -> Option<&str> {
        self.faults.iter().find_map(|f| match f {
            FaultSpec::Drone { name, .. } => Some(name.as_str()),
            _ => None,
        })
    }

    /// The event the README says the station answers the fault with (about its drone): a
    /// dropped link and a stall beyond the link timeout are `link_lost`, a shorter stall
    /// `stale_position`, a restart `rebooted`, a sag `battery`, a dropout
    /// `position_uncertain`; the radio's loss and latency and the station's stall none.
    pub fn expected_event(&self) -> Option<EventKind> {
        self.faults.iter().find_map(|f| match f {
            FaultSpec::Drone { fault, .. } => Some(match fault {
                Fault::LinkDrop => EventKind::LinkLost,
                Fault::Stall { d_s } if *d_s > LINK_TIMEOUT_S => EventKind::LinkLost,
                Fault::Stall { .. } => EventKind::StalePosition,
                Fault::Reboot => EventKind::Rebooted,
                Fault::BatterySag => EventKind::Battery,
                Fault::PositioningDropout { .. } => EventKind::PositionUncertain,
            }),
            _ => None,
        })
    }

    /// The exit status the README documents for it: a drone fault lands that drone (4);
    /// the radio's loss and latency and a short station stall fly on (0).
    pub fn expected_exit(&self) -> u8 {
        if self.hurt().is_some() { 4 } else { 0 }
    }
}

/// Where the clean run says the mission is at its worst: the law time of its closest
/// approach and the first drone of that pair.
#[derive(Debug, Clone, PartialEq)]
pub struct Worst {
    /// Law time, s.
    pub t_s: f64,
    /// The drone.
    pub drone: String,
}

impl Worst {
    /// The worst moment of a clean run's summary (its closest pair), or, with no pair, a
    /// second into the law phase and the first agent.
    pub fn of(summary: &FlightSummary, mission: &Mission) -> Worst {
        let (a, _, t) = &summary.metrics.min_pair;
        let crazyflies = mission.crazyflies();
        let first = (crazyflies.iter().find(|c| c.agent)).map(|c| c.name.clone());
        match (a.is_empty() || !t.is_finite(), first) {
            (false, _) => Worst {
                t_s: (t * 100.0).round() / 100.0,
                drone: a.clone(),
            },
            (true, f) => Worst {
                t_s: 1.0,
                drone: f.unwrap_or_default(),
            },
        }
    }
}

/// The faults of the matrix for one mode, after its clean run: the radio's and, at `worst`,
/// each drone fault and the station's stall.
pub fn faults_at(worst: &Worst) -> Vec<Vec<FaultSpec>> {
    let (t_s, name) = (worst.t_s, worst.drone.clone());
    let drone = |fault| {
        vec![FaultSpec::Drone {
            name: name.clone(),
            t_s,
            fault,
        }]
    };
    vec![
        vec![FaultSpec::Loss(0.05)],
        vec![FaultSpec::Loss(0.2)],
        vec![FaultSpec::Latency(10.0)],
        vec![FaultSpec::Latency(30.0)],
        drone(Fault::LinkDrop),
        drone(Fault::Stall { d_s: SHORT_STALL_S }),
        drone(Fault::Stall { d_s: LONG_STALL_S }),
        drone(Fault::Reboot),
        drone(Fault::BatterySag),
        drone(Fault::PositioningDropout { d_s: DROPOUT_S }),
        vec![FaultSpec::StationStall {
            t_s,
            d_s: STATION_STALL_S,
        }],
    ]
}

/// Every output mode, in the order the campaign flies them.
pub const MODES: [OutputMode; 3] = [
    OutputMode::FullState,
    OutputMode::Velocity,
    OutputMode::Attitude,
];

/// What one run came to.
#[derive(Debug, Clone, Serialize)]
pub struct Run {
    /// The faults, as written ("none" for the clean run).
    pub fault: String,
    /// The output mode.
    pub mode: String,
    /// Whether the outcome is acceptable.
    pub ok: bool,
    /// Why not, one reason each.
    pub why: Vec<String>,
    /// The closest two bodies (truth), m.
    pub min_pair_distance_m: f64,
    /// The station's final state of every drone.
    pub final_state: BTreeMap<String, FinalState>,
    /// The station's events, as "kind" or "kind: drone".
    pub events: Vec<String>,
    /// The exit status.
    pub exit: u8,
}

/// The whole campaign.
#[derive(Debug, Clone, Serialize)]
pub struct Campaign {
    /// Whether every run is acceptable.
    pub ok: bool,
    /// The runs, in the order flown.
    pub runs: Vec<Run>,
}

/// The truth of a run, by drone name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NamedTruth {
    /// The closest two bodies, m (infinite: never two in the air).
    pub closest_m: f64,
    /// Those two, and when (law time, s).
    pub closest_pair: Option<(String, String, f64)>,
    /// Who left the geofence, and when (law time, s).
    pub left_fence: Vec<(String, f64)>,
    /// Who fell, and when (law time, s).
    pub fell: Vec<(String, f64)>,
    /// Who did not end on the floor with the motors off.
    pub airborne_at_end: Vec<String>,
}

impl NamedTruth {
    /// The world's truth, its bodies named by `names` (the world's order), its times taken
    /// from the law phase's start `law_start_s` (world time, s).
    pub fn of(truth: &Truth, names: &[String], law_start_s: f64) -> NamedTruth {
        let pick = |v: &[Option<f64>]| -> Vec<(String, f64)> {
            (v.iter().zip(names))
                .filter_map(|(t, n)| t.map(|t| (n.clone(), t - law_start_s)))
                .collect()
        };
        NamedTruth {
            closest_m: truth.closest.map_or(f64::INFINITY, |c| c.distance),
            closest_pair: truth.closest.and_then(|c| {
                let name = |k: usize| names.get(k).cloned();
                Some((name(c.pair.0)?, name(c.pair.1)?, c.t_s - law_start_s))
            }),
            left_fence: pick(&truth.left_fence),
            fell: pick(&truth.fell),
            airborne_at_end: (0..names.len())
                .filter(|&k| !truth.grounded(k))
                .map(|k| names[k].clone())
                .collect(),
        }
    }
}

/// What the station said of a run: the drones its events name, its final states, its exit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Said {
    /// Each event's kind and the drone it names (None: the swarm's).
    pub events: Vec<(EventKind, Option<String>)>,
    /// Each drone's final state.
    pub final_state: BTreeMap<String, FinalState>,
    /// The exit status.
    pub exit: u8,
}

impl Said {
    /// What `summary` says.
    pub fn of(summary: &FlightSummary) -> Said {
        Said {
            events: (summary.safety_events.iter())
                .map(|e| (e.kind, e.drone.clone()))
                .collect(),
            final_state: summary.final_state.clone(),
            exit: summary.outcome.exit_code(),
        }
    }
}

/// Judges one run, pure: every reason it is not acceptable (none: it is).
pub fn judge(case: &Case, min_distance: f64, summary: &Said, truth: &NamedTruth) -> Vec<String> {
    let mut why = Vec::new();
    let floor = min_distance - PAIR_TOLERANCE_M;
    if truth.closest_m < floor {
        let who = truth
            .closest_pair
            .as_ref()
            .map_or(String::from("two bodies"), |(a, b, t)| {
                format!("{a} and {b} at {t:.2} s:")
            });
        why.push(format!(
            "{who} {:.3} m apart, below {floor:.3} m",
            truth.closest_m
        ));
    }
    for (n, t) in &truth.left_fence {
        why.push(format!("{n} left the geofence at {t:.2} s"));
    }
    for n in &truth.airborne_at_end {
        why.push(format!("{n} did not end on the floor with its motors off"));
    }
    let said = |n: &str| summary.events.iter().any(|(_, d)| d.as_deref() == Some(n));
    for (n, t) in &truth.fell {
        if !said(n) {
            why.push(format!("{n} fell at {t:.2} s without an event"));
        }
    }
    for (n, s) in &summary.final_state {
        if *s == FinalState::Airborne {
            why.push(format!("{n} is called airborne at the end"));
        }
    }
    if let (Some(n), Some(kind)) = (case.hurt(), case.expected_event())
        && !(summary.events.iter()).any(|(k, d)| *k == kind && d.as_deref() == Some(n))
    {
        why.push(format!(
            "the fault on {n} is said by no `{}` event",
            kind.name()
        ));
    }
    let exit = summary.exit;
    if exit != case.expected_exit() {
        why.push(format!("exit {exit}, documented {}", case.expected_exit()));
    }
    why
}

/// Flies one case of `mission` in the simulator (virtual time when the runtime's clock is
/// paused) and judges it.
pub async fn fly_case(
    mission: &Mission,
    case: &Case,
    model: Model,
    seed: u64,
    opts: &FlightOptions,
) -> Result<(Run, FlightSummary), CampaignError> {
    let mut mission = mission.clone();
    let faults =
        Faults::resolve(&case.faults, &mission, true).map_err(|source| CampaignError::Fault {
            spec: case.label(),
            source,
        })?;
    let world = simulate_with(&mut mission, model, seed, &faults)?;
    world.watch_truth(mission.safety.geofence);
    let names = names_of(&world, &mission);
    let opts = FlightOptions {
        output: case.mode,
        station_stall: faults.station_stall,
        recorder: None,
        operator: None,
        progress: None,
        ..opts.clone()
    };
    let transport = Arc::new(Transport::new(Some(world.clone())));
    let summary = fly(&mission, transport, &opts)
        .await
        .map_err(|e| CampaignError::Flight {
            fault: case.label(),
            mode: case.mode,
            source: Box::new(e),
        })?;
    let start = world.law_start_s().unwrap_or(0.0);
    let truth = NamedTruth::of(&world.truth().unwrap_or_default(), &names, start);
    drop(world);
    let why = judge(
        case,
        mission.separation.min_distance,
        &Said::of(&summary),
        &truth,
    );
    let run = Run {
        fault: case.label(),
        mode: summary.output.clone(),
        ok: why.is_empty(),
        why,
        min_pair_distance_m: truth.closest_m,
        final_state: summary.final_state.clone(),
        events: (summary.safety_events.iter())
            .map(|e| match &e.drone {
                Some(d) => format!("{}: {d}", e.kind.name()),
                None => e.kind.name().to_string(),
            })
            .collect(),
        exit: summary.outcome.exit_code(),
    };
    Ok((run, summary))
}

/// The world's bodies named as the mission names them.
fn names_of(world: &World, mission: &Mission) -> Vec<String> {
    let crazyflies = mission.crazyflies();
    (world.addresses().iter())
        .map(|a| {
            crazyflies
                .iter()
                .find(|c| {
                    matches!(&c.uri, LinkUri::Sim(r)
                        if r.dongle == a.radio && r.channel == a.channel && r.address == a.address)
                })
                .map_or_else(|| format!("{a:?}"), |c| c.name.clone())
        })
        .collect()
}

/// Flies the whole matrix on `mission`, `report` told of each run as it ends.
pub async fn run(
    mission: &Mission,
    model: Model,
    seed: u64,
    opts: &FlightOptions,
    mut report: impl FnMut(&Run),
) -> Result<Campaign, CampaignError> {
    // One TOC cache for the campaign: the first run downloads the TOCs, the rest connect
    // warm, as a lab's flights do (a cold download over a slow host, 20 ms a round trip at
    // latency=10, would not fit the connect timeout).
    let cache = std::env::temp_dir().join(format!("cfbridge-campaign-{}", std::process::id()));
    let opts = FlightOptions {
        toc_cache: Some(opts.toc_cache.clone().unwrap_or_else(|| cache.clone())),
        ..opts.clone()
    };
    let runs = run_all(mission, model, seed, &opts, &mut report).await;
    let _ = std::fs::remove_dir_all(&cache);
    let runs = runs?;
    Ok(Campaign {
        ok: runs.iter().all(|r| r.ok),
        runs,
    })
}

async fn run_all(
    mission: &Mission,
    model: Model,
    seed: u64,
    opts: &FlightOptions,
    report: &mut impl FnMut(&Run),
) -> Result<Vec<Run>, CampaignError> {
    let mut runs = Vec::new();
    for mode in MODES {
        let clean = Case {
            faults: Vec::new(),
            mode,
        };
        let (run, summary) = fly_case(mission, &clean, model, seed, opts).await?;
        report(&run);
        runs.push(run);
        let worst = Worst::of(&summary, mission);
        for faults in faults_at(&worst) {
            let case = Case { faults, mode };
            let (run, _) = fly_case(mission, &case, model, seed, opts).await?;
            report(&run);
            runs.push(run);
        }
    }
    Ok(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_matrix_puts_each_drone_fault_at_the_worst_moment() {
        let worst = Worst {
            t_s: 1.45,
            drone: "cf2".into(),
        };
        let f = faults_at(&worst);
        assert_eq!(f.len(), 11);
        let written: Vec<String> = f.iter().map(|c| c[0].to_string()).collect();
        assert!(
            written.contains(&"reboot=cf2@1.45".to_string()),
            "{written:?}"
        );
        assert!(written.contains(&"stall=cf2@1.45+0.8".to_string()));
        assert!(written.contains(&"positioning-dropout=cf2@1.45+3".to_string()));
        assert!(written.contains(&"station-stall=1.45+0.3".to_string()));
        let case = |f: &[FaultSpec]| Case {
            faults: f.to_vec(),
            mode: OutputMode::Velocity,
        };
        assert_eq!(case(&f[0]).expected_exit(), 0, "loss flies on");
        assert_eq!(case(&f[4]).expected_exit(), 4, "a link drop lands");
        let kinds: Vec<_> = f.iter().map(|c| case(c).expected_event()).collect();
        assert_eq!(kinds[0], None, "loss");
        assert_eq!(kinds[4], Some(EventKind::LinkLost), "link drop");
        assert_eq!(
            kinds[5],
            Some(EventKind::StalePosition),
            "a stall within the timeout"
        );
        assert_eq!(kinds[6], Some(EventKind::LinkLost), "a stall beyond it");
        assert_eq!(kinds[9], Some(EventKind::PositionUncertain), "dropout");
        assert_eq!(kinds[10], None, "station stall");
        assert_eq!(case(&[]).label(), "none");
    }

    #[test]
    fn a_run_is_judged_by_its_truth_and_by_what_was_said() {
        let case = Case {
            faults: vec!["reboot=cf1@2".parse().unwrap()],
            mode: OutputMode::FullState,
        };
        let landed = |s| [("cf1".to_string(), s), ("cf2".into(), FinalState::Landed)];
        let said = Said {
            events: vec![
                (EventKind::Rebooted, Some("cf1".into())),
                (EventKind::LandAll, None),
            ],
            final_state: landed(FinalState::Crashed).into(),
            exit: 4,
        };
        let truth = NamedTruth {
            closest_m: 0.24,
            fell: vec![("cf1".into(), 2.1)],
            ..NamedTruth::default()
        };
        assert!(judge(&case, 0.25, &said, &truth).is_empty());

        let bad = NamedTruth {
            closest_m: 0.2,
            closest_pair: Some(("cf1".into(), "cf2".into(), 1.25)),
            left_fence: vec![("cf2".into(), 3.0)],
            fell: vec![("cf2".into(), 3.5)],
            airborne_at_end: vec!["cf2".into()],
        };
        let quiet = Said {
            // An event about cf1, but not the one its fault calls for.
            events: vec![(EventKind::Battery, Some("cf1".into()))],
            final_state: landed(FinalState::Airborne).into(),
            exit: 0,
        };
        let why = judge(&case, 0.25, &quiet, &bad);
        assert_eq!(why.len(), 7, "{why:?}");
        for w in [
            "cf1 and cf2 at 1.25 s: 0.200 m apart",
            "cf2 left the geofence",
            "cf2 did not end on the floor",
            "cf2 fell at 3.50 s without an event",
            "cf1 is called airborne",
            "the fault on cf1 is said by no `rebooted` event",
            "exit 0, documented 4",
        ] {
            assert!(why.iter().any(|x| x.contains(w)), "{w}: {why:?}");
        }
    }
}
