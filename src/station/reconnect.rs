//! Connecting a lost link again, in the background, while the flight goes on: the link is
//! opened anew, crazyflie-lib connects over it (its TOCs from the cache), the position and
//! health logs are set up again (the firmware drops its log blocks once its radio has been
//! quiet for a second, and crazyflie-lib resets logging on connect anyway), and the drone is
//! handed back once a sample and a health reading of the new link are in. A link is only
//! opened to a drone that answers a probe ([`Transport::answers`]: one packet, so a drone
//! out of reach costs its dongle's other links almost nothing); probes and attempts go on
//! for as long as the machine asked. A drone whose firmware restarted meanwhile (its clock
//! went back) has its parameters set again. What to do with a drone that is back is the
//! machine's decision ([`super::machine`]), not this module's.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tokio::time::{Instant, sleep, timeout};
use tracing::{info, warn};

use super::connect::{Linked, Params, link_up};
use super::flight::FlightError;
use super::health::Health;
use super::position::{OnboardEstimate, PositionSource, restarted};
use super::toc_cache::TocStore;
use super::transport::Transport;
use crate::mission::Crazyflie as MissionCrazyflie;

/// Pause between probes, and after a failed attempt.
const PAUSE: Duration = Duration::from_millis(50);

/// A drone whose link is back.
pub struct Back {
    /// Which flyer.
    pub k: usize,
    /// Its new connection.
    pub linked: Linked,
    /// Its firmware restarted while it was out of reach (its parameters were set again).
    pub rebooted: bool,
}

/// What a reconnection needs: how to open links, and the logs to set up again.
pub struct Reconnector {
    transport: Arc<Transport>,
    tocs: TocStore,
    estimate: OnboardEstimate,
    health: Health,
    params: Params,
    tasks: JoinSet<()>,
    tx: mpsc::UnboundedSender<Back>,
    rx: mpsc::UnboundedReceiver<Back>,
}

impl Reconnector {
    /// A reconnector over `transport` (TOCs from `tocs`), setting up `estimate` and `health`
    /// on the links it brings back, and `params` on a firmware that restarted.
    pub fn new(
        transport: Arc<Transport>,
        tocs: TocStore,
        (estimate, health): (OnboardEstimate, Health),
        params: Params,
    ) -> Reconnector {
        let (tx, rx) = mpsc::unbounded_channel();
        Reconnector {
            transport,
            tocs,
            estimate,
            health,
            params,
            tasks: JoinSet::new(),
            tx,
            rx,
        }
    }

    /// Starts reconnecting flyer `k` (of `spec`) for up to `window`.
    pub fn start(&mut self, k: usize, spec: MissionCrazyflie, window: Duration) {
        let (transport, tocs) = (self.transport.clone(), self.tocs.clone());
        let (estimate, health, tx) = (self.estimate.clone(), self.health.clone(), self.tx.clone());
        let params = self.params.clone();
        let span = tracing::info_span!("reconnect", drone = %spec.name);
        let task = async move {
            let logs = Logs {
                estimate: &estimate,
                health: &health,
                params: &params,
            };
            match again(k, &spec, (&transport, &tocs), logs, window).await {
                Some(back) => {
                    info!(rebooted = back.rebooted, "reconnected");
                    let _ = tx.send(back);
                }
                None => warn!("not reconnected within {:.1} s", window.as_secs_f64()),
            }
        };
        self.tasks
            .spawn(tracing::Instrument::instrument(task, span));
    }

    /// The flyers whose link is back since the last call, with their new connection.
    pub fn back(&mut self) -> Vec<Back> {
        let mut out = Vec::new();
        while let Ok(b) = self.rx.try_recv() {
            out.push(b);
        }
        out
    }
}

/// What a new link must carry: the logs, and the parameters after a restart.
#[derive(Clone, Copy)]
struct Logs<'a> {
    estimate: &'a OnboardEstimate,
    health: &'a Health,
    params: &'a Params,
}

/// Probes flyer `k` and, once it answers, attempts to bring it back, until `window` is over.
/// Whether its firmware restarted is judged against its last sample before the loss, taken
/// once: a failed attempt may already have put a sample of the new firmware in its place.
async fn again(
    k: usize,
    spec: &MissionCrazyflie,
    (transport, tocs): (&Transport, &TocStore),
    logs: Logs<'_>,
    window: Duration,
) -> Option<Back> {
    let deadline = Instant::now() + window;
    let before = logs.estimate.latest(spec.object);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return None;
        }
        // An attempt has the rest of the window: a drone that stops answering again ends it
        // sooner, its link declared dead (no acknowledgement for a second).
        if transport.answers(&spec.uri).await {
            match timeout(left, attempt(k, spec, (transport, tocs), logs, left)).await {
                Ok(Ok((linked, after))) => {
                    let rebooted = before.is_some_and(|b| restarted(b.source_ms, after));
                    if rebooted {
                        set_again(spec, &linked, logs.params, before).await;
                    }
                    return Some(Back {
                        k,
                        linked,
                        rebooted,
                    });
                }
                Ok(Err(e)) => info!("attempt failed: {e}"),
                Err(_) => info!("attempt timed out"),
            }
        }
        sleep(PAUSE.min(deadline.saturating_duration_since(Instant::now()))).await;
    }
}

/// Time allowed to set a restarted firmware's parameters again (each write waits up to 2 s).
const PARAMS_TIME: Duration = Duration::from_secs(5);

/// A restarted firmware's parameters, set again, its Kalman filter started where the drone
/// was last seen (on the floor: a drone that was up fell).
async fn set_again(
    spec: &MissionCrazyflie,
    linked: &Linked,
    params: &Params,
    before: Option<super::position::Sample>,
) {
    warn!("its firmware restarted while out of reach: setting its parameters again");
    let at = before.map_or(spec.initial_position, |s| {
        nalgebra::Vector3::new(s.p.x, s.p.y, spec.initial_position.z)
    });
    match timeout(PARAMS_TIME, params.apply_at(spec, &linked.cf, at)).await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => warn!("cannot set its parameters again: {e}"),
        Err(_) => warn!("its parameters not set again within {PARAMS_TIME:?}"),
    }
}

/// One attempt: the link, crazyflie-lib, the logs, and the first reading of each. Returns the
/// connection and the firmware timestamp of its first sample.
async fn attempt(
    k: usize,
    spec: &MissionCrazyflie,
    (transport, tocs): (&Transport, &TocStore),
    logs: Logs<'_>,
    wait: Duration,
) -> Result<(Linked, u32), FlightError> {
    let linked = link_up(spec, transport, tocs, wait).await?;
    let since = Instant::now();
    logs.estimate
        .attach(spec.object, &spec.name, &linked.cf)
        .await?;
    logs.health.attach(k, &spec.name, &linked.cf).await?;
    loop {
        let fresh = logs
            .estimate
            .latest(spec.object)
            .filter(|s| s.received >= since);
        if let Some(s) = fresh
            && logs.health.get(k).is_some()
        {
            return Ok((linked, s.source_ms));
        }
        sleep(Duration::from_millis(10)).await;
    }
}
