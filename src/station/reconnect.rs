//! Connecting a lost link again, in the background, while the flight goes on: the link is
//! opened anew, crazyflie-lib connects over it (its TOCs from the cache), the position and
//! health logs are set up again (the firmware drops its log blocks once its radio has been
//! quiet for a second, and crazyflie-lib resets logging on connect anyway), and the drone is
//! handed back once a sample and a health reading of the new link are in. Attempts are
//! repeated until [`RECONNECT_S`] is over. What to do with a drone that is back is the
//! machine's decision ([`super::machine`]), not this module's.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tokio::time::{Instant, sleep, timeout};
use tracing::{info, warn};

use super::connect::{Linked, link_up};
use super::flight::FlightError;
use super::health::Health;
use super::machine::RECONNECT_S;
use super::position::{OnboardEstimate, PositionSource};
use super::toc_cache::TocStore;
use super::transport::Transport;
use crate::mission::Crazyflie as MissionCrazyflie;

/// Longest single attempt, s: a link to a drone out of reach opens (crazyflie-link does not
/// wait for an acknowledgement to open) and then times out after a second.
const ATTEMPT: Duration = Duration::from_millis(1000);

/// Pause between attempts.
const PAUSE: Duration = Duration::from_millis(100);

/// What a reconnection needs: how to open links, and the logs to set up again.
pub struct Reconnector {
    transport: Arc<Transport>,
    tocs: TocStore,
    estimate: OnboardEstimate,
    health: Health,
    tasks: JoinSet<()>,
    tx: mpsc::UnboundedSender<(usize, Linked)>,
    rx: mpsc::UnboundedReceiver<(usize, Linked)>,
}

impl Reconnector {
    /// A reconnector over `transport` (TOCs from `tocs`), setting up `estimate` and `health`
    /// on the links it brings back.
    pub fn new(
        transport: Arc<Transport>,
        tocs: TocStore,
        estimate: OnboardEstimate,
        health: Health,
    ) -> Reconnector {
        let (tx, rx) = mpsc::unbounded_channel();
        Reconnector {
            transport,
            tocs,
            estimate,
            health,
            tasks: JoinSet::new(),
            tx,
            rx,
        }
    }

    /// Starts reconnecting flyer `k` (of `spec`) for up to [`RECONNECT_S`].
    pub fn start(&mut self, k: usize, spec: MissionCrazyflie) {
        let (transport, tocs) = (self.transport.clone(), self.tocs.clone());
        let (estimate, health, tx) = (self.estimate.clone(), self.health.clone(), self.tx.clone());
        let span = tracing::info_span!("reconnect", drone = %spec.name);
        let task = async move {
            let window = Duration::from_secs_f64(RECONNECT_S);
            let logs = Logs {
                estimate: &estimate,
                health: &health,
            };
            match again(k, &spec, &transport, &tocs, logs, window).await {
                Some(linked) => {
                    info!("reconnected");
                    let _ = tx.send((k, linked));
                }
                None => warn!("not reconnected within {RECONNECT_S} s"),
            }
        };
        self.tasks
            .spawn(tracing::Instrument::instrument(task, span));
    }

    /// The flyers whose link is back since the last call, with their new connection.
    pub fn back(&mut self) -> Vec<(usize, Linked)> {
        let mut out = Vec::new();
        while let Ok(b) = self.rx.try_recv() {
            out.push(b);
        }
        out
    }
}

/// The logs a new link must carry.
#[derive(Clone, Copy)]
struct Logs<'a> {
    estimate: &'a OnboardEstimate,
    health: &'a Health,
}

/// Attempts to bring flyer `k` back until `window` is over.
async fn again(
    k: usize,
    spec: &MissionCrazyflie,
    transport: &Transport,
    tocs: &TocStore,
    logs: Logs<'_>,
    window: Duration,
) -> Option<Linked> {
    let deadline = Instant::now() + window;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return None;
        }
        let wait = left.min(ATTEMPT);
        match timeout(wait, attempt(k, spec, transport, tocs, logs, wait)).await {
            Ok(Ok(linked)) => return Some(linked),
            Ok(Err(e)) => info!("attempt failed: {e}"),
            Err(_) => info!("attempt timed out"),
        }
        sleep(PAUSE.min(deadline.saturating_duration_since(Instant::now()))).await;
    }
}

/// One attempt: the link, crazyflie-lib, the logs, and the first reading of each.
async fn attempt(
    k: usize,
    spec: &MissionCrazyflie,
    transport: &Transport,
    tocs: &TocStore,
    logs: Logs<'_>,
    wait: Duration,
) -> Result<Linked, FlightError> {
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
            .is_some_and(|s| s.received >= since);
        if fresh && logs.health.get(k).is_some() {
            return Ok(linked);
        }
        sleep(Duration::from_millis(10)).await;
    }
}
