//! `cfbridge check`: load a mission, run the Theorem 1 check, and say so as a table or JSON.
//! Exit 0 when every condition holds, 1 when one fails, 2 when the file is invalid.
//!
//! Besides the theorem's conditions, a "separation" condition: with the separation filter on,
//! no two formation spots may come closer than `separation.min_distance` (the filter would
//! never let the agents reach them); and [`crate::airspace`]'s: every start, take-off point
//! and spot inside the geofence, and within what a full-state packet carries; and
//! [`crate::radio_load`]'s: each dongle's load within its capacity.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::mission::{Mission, Problem, closest_spots};
use crate::radio_load::DongleLoad;
use crate::separation::FilterMode;
use crate::theorem::{self, Condition, TheoremReport};

/// Name of the separation condition in the table and the JSON.
pub const SEPARATION_CONDITION: &str = "separation: spot distance > min_distance";

/// The result of checking one mission file.
#[derive(Debug)]
pub enum CheckOutcome {
    /// The file is a valid mission; the report says whether the gains pass.
    Checked {
        /// The mission.
        mission: Box<Mission>,
        /// The Theorem 1 report, with the separation condition last.
        report: TheoremReport,
        /// The formation's closest spots against the separation filter.
        separation: SeparationCheck,
    },
    /// The file is not a valid mission.
    Invalid {
        /// Everything wrong with it.
        problems: Vec<Problem>,
    },
}

/// The `--json` form.
#[derive(Debug, Serialize)]
pub struct CheckJson<'a> {
    /// Every condition holds.
    pub ok: bool,
    /// Eigenvalues of L + diag(delta), ascending.
    pub eigenvalues: &'a [f64],
    /// Every condition.
    pub conditions: &'a [Condition],
    /// Problems with the file.
    pub errors: &'a [Problem],
    /// The formation against the separation filter (null when the file is invalid).
    pub separation: Option<&'a SeparationCheck>,
    /// Each dongle's load (empty when the file is invalid).
    pub radio_load: Vec<DongleLoad>,
}

/// The two closest formation spots of the law phase.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosestSpots {
    /// One drone.
    pub a: String,
    /// The other.
    pub b: String,
    /// Law-phase time, s.
    pub t: f64,
    /// Their distance (vertical part divided by z_scale), m.
    pub distance: f64,
    /// `distance - min_distance`, m (the condition fails when <= 0).
    pub margin: f64,
}

/// The formation's spots against the separation filter's `min_distance`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeparationCheck {
    /// The filter's mode.
    pub mode: FilterMode,
    /// Whether the condition applies (not with mode = "off").
    pub applies: bool,
    /// Smallest allowed distance, m.
    pub min_distance: f64,
    /// Vertical distances count divided by this.
    pub z_scale: f64,
    /// The closest two spots (None with a single drone).
    pub closest: Option<ClosestSpots>,
}

impl SeparationCheck {
    /// Looks at `mission`'s formation spots.
    pub fn of(mission: &Mission) -> SeparationCheck {
        let s = &mission.separation;
        let closest = closest_spots(mission).map(|(i, j, t, distance)| ClosestSpots {
            a: mission.drones[i].name.clone(),
            b: mission.drones[j].name.clone(),
            t,
            distance,
            margin: distance - s.min_distance,
        });
        SeparationCheck {
            mode: s.mode,
            applies: s.mode != FilterMode::Off,
            min_distance: s.min_distance,
            z_scale: s.z_scale,
            closest,
        }
    }

    /// The condition for the table: holds when the closest spots are farther apart than
    /// `min_distance`, when the filter is off, or when there is no pair.
    pub fn condition(&self) -> Condition {
        let zs = if self.z_scale == 1.0 {
            String::new()
        } else {
            format!(", dz / {}", self.z_scale)
        };
        let (holds, margin, detail) = match (&self.closest, self.applies) {
            (_, false) => (
                true,
                f64::MAX,
                "not checked: mode = \"off\" (the paper's law alone)".to_string(),
            ),
            (None, true) => (true, f64::MAX, "a single drone: no pair".to_string()),
            (Some(c), true) => {
                let detail = if c.margin > 0.0 {
                    format!(
                        "closest spots {}-{} at t = {:.2} s: {:.4} m vs min_distance {} m{zs}",
                        c.a, c.b, c.t, c.distance, self.min_distance
                    )
                } else {
                    format!(
                        "spots of {} and {} are {:.4} m apart at t = {:.2} s, closer than min_distance {} m{zs}: the {} filter cannot reach the formation",
                        c.a,
                        c.b,
                        c.distance,
                        c.t,
                        self.min_distance,
                        self.mode.name()
                    )
                };
                (c.margin > 0.0 && c.margin.is_finite(), c.margin, detail)
            }
        };
        Condition {
            name: SEPARATION_CONDITION.to_string(),
            holds,
            margin,
            detail,
        }
    }
}

/// The conditions `check` holds a valid mission to (Theorem 1's, the separation condition,
/// then the geofence and packet-range conditions of [`crate::airspace`]), and the separation
/// check.
pub fn report_of(mission: &Mission) -> (TheoremReport, SeparationCheck) {
    let mut report = theorem::check(
        &mission.law,
        &mission.law_start_positions(),
        &mission.object_names(),
    );
    let separation = SeparationCheck::of(mission);
    report.conditions.push(separation.condition());
    report
        .conditions
        .extend(crate::airspace::conditions(mission));
    report
        .conditions
        .extend(crate::radio_load::conditions(mission));
    (report, separation)
}

/// Why `fly` and `sim` refuse `mission` (the conditions it fails, one line each), or None
/// when `check` accepts it.
pub fn refusal(mission: &Mission) -> Option<String> {
    let (report, _) = report_of(mission);
    let lines: Vec<String> = report
        .failures()
        .map(|c| format!("  {}: {}", c.name, c.detail))
        .collect();
    (!lines.is_empty()).then(|| lines.join("\n"))
}

impl CheckOutcome {
    /// Loads and checks the mission at `path`.
    pub fn run(path: &Path) -> CheckOutcome {
        match Mission::load(path) {
            Ok(mission) => {
                let (report, separation) = report_of(&mission);
                CheckOutcome::Checked {
                    mission: Box::new(mission),
                    report,
                    separation,
                }
            }
            Err(e) => CheckOutcome::Invalid {
                problems: e.problems(),
            },
        }
    }

    /// 0: every condition holds; 1: a condition fails; 2: the file is invalid.
    pub fn exit_code(&self) -> u8 {
        match self {
            CheckOutcome::Checked { report, .. } if report.ok() => 0,
            CheckOutcome::Checked { .. } => 1,
            CheckOutcome::Invalid { .. } => 2,
        }
    }

    /// The JSON document of `--json`.
    pub fn json(&self) -> String {
        let doc = match self {
            CheckOutcome::Checked {
                mission,
                report,
                separation,
            } => CheckJson {
                ok: report.ok(),
                eigenvalues: &report.eigenvalues,
                conditions: &report.conditions,
                errors: &[],
                separation: Some(separation),
                radio_load: crate::radio_load::loads(mission),
            },
            CheckOutcome::Invalid { problems } => CheckJson {
                ok: false,
                eigenvalues: &[],
                conditions: &[],
                errors: problems,
                separation: None,
                radio_load: Vec::new(),
            },
        };
        serde_json::to_string_pretty(&doc).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// The human-readable form: the mission, then the table, then the verdict.
    pub fn text(&self) -> String {
        let mut s = String::new();
        match self {
            CheckOutcome::Invalid { problems } => {
                let _ = writeln!(s, "invalid mission file:");
                for p in problems {
                    let _ = writeln!(s, "  {p}");
                }
            }
            CheckOutcome::Checked {
                mission, report, ..
            } => {
                let _ = writeln!(s, "{mission}");
                let ev: Vec<String> = report
                    .eigenvalues
                    .iter()
                    .map(|l| format!("{l:.4}"))
                    .collect();
                let _ = writeln!(
                    s,
                    "Theorem 1, M = L + diag(delta): eigenvalues {}",
                    ev.join(", ")
                );
                let w = report
                    .conditions
                    .iter()
                    .map(|c| c.name.len())
                    .max()
                    .unwrap_or(9)
                    .max(9);
                let _ = writeln!(
                    s,
                    "  {:<w$}  {:<5}  {:>12}  detail",
                    "condition", "holds", "margin"
                );
                for c in &report.conditions {
                    let _ = writeln!(
                        s,
                        "  {:<w$}  {:<5}  {:>12}  {}",
                        c.name,
                        if c.holds { "yes" } else { "NO" },
                        format_margin(c.margin),
                        c.detail
                    );
                }
                let failed: Vec<&Condition> = report.failures().collect();
                if failed.is_empty() {
                    let _ = writeln!(s, "every condition holds");
                } else {
                    for c in failed {
                        let _ = writeln!(
                            s,
                            "FAILS: {} (margin {}: {})",
                            c.name,
                            format_margin(c.margin),
                            c.detail
                        );
                    }
                }
            }
        }
        s
    }
}

fn format_margin(m: f64) -> String {
    if m == f64::MAX {
        "-".to_string()
    } else if m != 0.0 && (m.abs() < 1e-3 || m.abs() >= 1e5) {
        format!("{m:.4e}")
    } else {
        format!("{m:.6}")
    }
}
