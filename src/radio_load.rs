//! Each dongle's load, checked before anything flies (one of `cfbridge check`'s conditions per
//! dongle) from the same radio model the simulator runs ([`cfbridge_sim::link::radio::load`]).
//! Pure.
//!
//! Every Crazyflie's link polls its dongle in turn, one transaction (a packet up, an
//! acknowledgement down) per turn, so a dongle must make, for each of its links, as many
//! transactions a second as its neediest link has packets to move one way: setpoints at the
//! law's rate (agents) and the emergency-stop keepalive up; the 100 Hz estimate and the 10 Hz
//! health logs down. A `udp://` link has no dongle and is not counted.

use std::collections::BTreeMap;

use cfbridge_sim::link::radio::{LinkDemand, Load, USABLE, load};
use serde::Serialize;

use crate::mission::{Crazyflie, Mission};
use crate::station::health::HEALTH_PERIOD_MS;
use crate::station::position::ESTIMATE_PERIOD_MS;
use crate::theorem::Condition;
use crate::uri::LinkUri;

/// The emergency-stop watchdog's keepalive, packets per second per flown drone.
const KEEPALIVE_PER_S: f64 = 4.0;

/// One dongle's load (`check --json`'s `radio_load`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DongleLoad {
    /// The dongle, as its URIs start (`radio://0`, `sim://1`).
    pub dongle: String,
    /// Its kind (`[radio] kind`).
    pub kind: String,
    /// Crazyflies on it.
    pub drones: usize,
    /// Transactions per second it must make.
    pub transactions_per_s: f64,
    /// Transactions per second it makes with these links (a mission may plan on
    /// [`USABLE`] of them).
    pub capacity_per_s: f64,
}

impl DongleLoad {
    /// Whether its links fit.
    pub fn fits(&self) -> bool {
        Load {
            transactions_per_s: self.transactions_per_s,
            capacity_per_s: self.capacity_per_s,
        }
        .fits()
    }
}

/// What one Crazyflie's link asks of its dongle.
fn demand(mission: &Mission, cf: &Crazyflie, channel: u8, address: [u8; 5]) -> LinkDemand {
    let setpoints = if cf.agent { mission.rate_hz } else { 0.0 };
    let keepalive = if cf.flown && mission.safety.estop_keepalive {
        KEEPALIVE_PER_S
    } else {
        0.0
    };
    LinkDemand {
        channel,
        address,
        up_per_s: setpoints + keepalive,
        down_per_s: 1000.0 / ESTIMATE_PERIOD_MS as f64 + 1000.0 / HEALTH_PERIOD_MS as f64,
    }
}

/// Every dongle's load, in dongle order (the links in the mission's order, as they take turns).
pub fn loads(mission: &Mission) -> Vec<DongleLoad> {
    let mut by: BTreeMap<(&'static str, u8), Vec<LinkDemand>> = BTreeMap::new();
    for cf in &mission.crazyflies() {
        let (scheme, a) = match &cf.uri {
            LinkUri::Radio(a) => ("radio", a),
            LinkUri::Sim(a) => ("sim", a),
            LinkUri::Udp { .. } => continue,
        };
        by.entry((scheme, a.dongle))
            .or_default()
            .push(demand(mission, cf, a.channel, a.address));
    }
    by.into_iter()
        .map(|((scheme, dongle), links)| {
            let kind = mission.radios.kind_of(dongle);
            let l = load(kind, &links);
            DongleLoad {
                dongle: format!("{scheme}://{dongle}"),
                kind: kind.name().to_string(),
                drones: links.len(),
                transactions_per_s: l.transactions_per_s,
                capacity_per_s: l.capacity_per_s,
            }
        })
        .collect()
}

/// One condition per dongle: its load within its capacity.
pub fn conditions(mission: &Mission) -> Vec<Condition> {
    loads(mission)
        .into_iter()
        .map(|l| Condition {
            name: format!("radio {}: load within capacity", l.dongle),
            holds: l.fits(),
            margin: USABLE * l.capacity_per_s - l.transactions_per_s,
            detail: format!(
                "{} Crazyflies on a Crazyradio {} need {:.0} transactions/s of the {:.0} it may plan on ({:.0} % of its {:.0}){}",
                l.drones,
                l.kind,
                l.transactions_per_s,
                USABLE * l.capacity_per_s,
                USABLE * 100.0,
                l.capacity_per_s,
                if l.fits() {
                    String::new()
                } else {
                    ": spread them over more dongles or lower phases.law.rate_hz".to_string()
                }
            ),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mission(extra: &str, drones: usize) -> Mission {
        let mut text = crate::bench::grid_mission(drones, 3.0);
        text.push_str(extra);
        Mission::parse(&text, "grid.toml").unwrap()
    }

    #[test]
    fn the_shipped_missions_fit_a_crazyradio_2_0() {
        for name in ["paper", "swap10", "swap50"] {
            let path = format!("{}/config/{name}.toml", env!("CARGO_MANIFEST_DIR"));
            let m = Mission::load(&path).unwrap();
            for l in loads(&m) {
                assert_eq!(l.kind, "2.0");
                assert!(l.fits(), "{name}: {l:?}");
            }
        }
    }

    #[test]
    fn the_paper_mission_does_not_fit_a_pa() {
        let path = format!("{}/config/paper.toml", env!("CARGO_MANIFEST_DIR"));
        let mut m = Mission::load(&path).unwrap();
        m.radios.kind = cfbridge_sim::link::DongleKind::CrazyradioPa;
        let l = &loads(&m)[0];
        assert_eq!((l.dongle.as_str(), l.drones), ("radio://0", 5));
        assert_eq!(l.transactions_per_s, 5.0 * 110.0);
        assert!(!l.fits(), "{l:?}");
        let c = &conditions(&m)[0];
        assert!(!c.holds && c.margin < 0.0);
        assert!(
            c.detail
                .contains("need 550 transactions/s of the 229 it may plan on (80 % of its 286)"),
            "{}",
            c.detail
        );
    }

    #[test]
    fn a_dongle_of_another_kind_is_counted_as_that_kind() {
        let m = mission("\n[radio]\nkind = \"2.0\"\ndongle = { 1 = \"pa\" }\n", 10);
        let kinds: Vec<_> = loads(&m).into_iter().map(|l| (l.dongle, l.kind)).collect();
        assert!(
            kinds.contains(&("radio://1".to_string(), "pa".to_string())),
            "{kinds:?}"
        );
        assert!(
            kinds.contains(&("radio://0".to_string(), "2.0".to_string())),
            "{kinds:?}"
        );
    }

    #[test]
    fn a_bad_radio_table_is_named() {
        let mut text = crate::bench::grid_mission(4, 3.0);
        text.push_str(
            "\n[radio]\nkind = \"3.0\"\ndongle = { x = \"pa\", 0 = \"usb\", \"01\" = \"pa\", 7 = \"pa\" }\n",
        );
        let e = Mission::parse(&text, "grid.toml").unwrap_err().to_string();
        assert!(e.contains("radio.kind") && e.contains("\"3.0\""), "{e}");
        assert!(e.contains("radio.dongle.x"), "{e}");
        assert!(e.contains("radio.dongle.0") && e.contains("\"usb\""), "{e}");
        assert!(e.contains("radio.dongle.01"), "written as 1 only: {e}");
        assert!(
            e.contains("radio.dongle.7") && e.contains("no Crazyflie"),
            "{e}"
        );
    }
}
