//! Each drone's link round trip, measured before take-off with the link service's echo
//! (CRTP port 15, channel 0: the firmware sends the packet back as it came), so the law can
//! act on where a drone will be when its command lands rather than where it was.
//!
//! A sample's age comes from the firmware's timestamps mapped onto the station's clock by
//! the fastest sample seen ([`super::position::ClockMap`]), so a constant delay (a loaded host,
//! a USB stack, the radio's turns) is invisible in it; and a command sent now acts one uplink
//! later. The round trip is about both together: in every output mode the law carries each
//! agent's state ahead by [`LEAD_FRACTION`] of it (at most [`MAX_LEAD_S`]) under the commands
//! it was sent meanwhile ([`super::output::ReferenceState::carried`]). A full-state setpoint
//! is an absolute reference for the moment it lands; velocity and attitude setpoints are
//! relative commands the onboard loops execute on their own fresh estimate, but the law that
//! chooses them still acts on a state one round trip old. Leading them was worse while the
//! state was carried by the last command alone (it multiplied that command by the window);
//! carried by each command for its own tick, on the fault campaigns at 30 ms of host latency
//! the closest pair went from 0.18 to 0.26 m (paper, attitude), 0.14 to 0.29 m and 0.08 to
//! 0.25 m (swap10, velocity and attitude).

use std::time::Duration;

use tokio::time::{Instant, timeout};
use tracing::{info, warn};

use super::connect::Flyer;

/// Echoes per drone; the fastest counts (the others waited behind other packets).
pub const PINGS: usize = 5;

/// Largest lead taken, s: a round trip longer than this is a link in trouble, which the
/// stale-sample rule judges.
pub const MAX_LEAD_S: f64 = 0.1;

/// The share of the round trip taken as the lead. The echo's round trip also holds the
/// firmware's turnaround (its answer waits in the transmit queue for a later transaction),
/// which neither a sample nor a setpoint waits. Measured, not derived: on the paper's fault
/// campaign and the swap missions 0.75 did best (1.0: swap50's decentralised form came to
/// 0.217 m; 0.5: full-state cut its motors in the air at 10 and 30 ms of host latency).
pub const LEAD_FRACTION: f64 = 0.75;

/// How long one echo is waited for.
const ECHO_WAIT: Duration = Duration::from_secs(1);

/// The lead of a drone whose echoes took `rtts` s: [`LEAD_FRACTION`] of the fastest, at
/// most [`MAX_LEAD_S`]; none answered: 0.
pub fn lead_of(rtts: &[f64]) -> f64 {
    rtts.iter()
        .copied()
        .filter(|r| r.is_finite() && *r >= 0.0)
        .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.min(r))))
        .map_or(0.0, |r| (LEAD_FRACTION * r).min(MAX_LEAD_S))
}

/// Every flyer's lead, by object (the mission's object order; `objects` of them; 0 for an
/// object no flyer carries), measured on all links at once.
pub async fn leads(flyers: &[Flyer], objects: usize) -> Vec<f64> {
    let each = flyers.iter().map(|f| async move {
        let cf = f.cf();
        let mut rtts = Vec::with_capacity(PINGS);
        for _ in 0..PINGS {
            let start = Instant::now();
            match timeout(ECHO_WAIT, cf.link_service.ping()).await {
                Ok(Ok(_)) => rtts.push(start.elapsed().as_secs_f64()),
                _ => break,
            }
        }
        if rtts.is_empty() {
            warn!(drone = %f.spec.name, "no echo before take-off: its commands are not led");
        }
        let lead = lead_of(&rtts);
        let fastest = rtts.iter().copied().fold(f64::INFINITY, f64::min);
        info!(drone = %f.spec.name, "link round trip {:.1} ms: lead {:.1} ms", fastest * 1e3, lead * 1e3);
        (f.spec.object, lead)
    });
    let mut out = vec![0.0; objects];
    for (k, lead) in futures::future::join_all(each).await {
        if let Some(o) = out.get_mut(k) {
            *o = lead;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fastest_echo_counts_capped_and_none_is_no_lead() {
        assert_eq!(lead_of(&[0.012, 0.004, 0.02]), 0.003);
        assert_eq!(lead_of(&[0.5]), MAX_LEAD_S);
        assert_eq!(lead_of(&[]), 0.0);
        assert_eq!(lead_of(&[f64::NAN, 0.004]), 0.003);
    }
}
