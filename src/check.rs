//! `cfbridge check`: load a mission, run the Theorem 1 check, and say so as a table or JSON.
//! Exit 0 when every condition holds, 1 when one fails, 2 when the file is invalid.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::mission::{Mission, Problem};
use crate::theorem::{self, Condition, TheoremReport};

/// The result of checking one mission file.
#[derive(Debug)]
pub enum CheckOutcome {
    /// The file is a valid mission; the report says whether the gains pass.
    Checked {
        /// The mission.
        mission: Box<Mission>,
        /// The Theorem 1 report.
        report: TheoremReport,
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
}

impl CheckOutcome {
    /// Loads and checks the mission at `path`.
    pub fn run(path: &Path) -> CheckOutcome {
        match Mission::load(path) {
            Ok(mission) => {
                let report = theorem::check(
                    &mission.law,
                    &mission.law_start_positions(),
                    &mission.object_names(),
                );
                CheckOutcome::Checked {
                    mission: Box::new(mission),
                    report,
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
            CheckOutcome::Checked { report, .. } => CheckJson {
                ok: report.ok(),
                eigenvalues: &report.eigenvalues,
                conditions: &report.conditions,
                errors: &[],
            },
            CheckOutcome::Invalid { problems } => CheckJson {
                ok: false,
                eigenvalues: &[],
                conditions: &[],
                errors: problems,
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
            CheckOutcome::Checked { mission, report } => {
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
