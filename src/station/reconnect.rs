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
use super::position::{OnboardEstimate, PositionSource, Sample, restarted};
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

/// What a reconnection needs: how to open links, the logs to set up again, and the
/// parameters for a firmware that restarted. Cloned into each attempt's task.
#[derive(Clone)]
struct Means {
    transport: Arc<Transport>,
    tocs: TocStore,
    estimate: OnboardEstimate,
    health: Health,
    params: Params,
}

/// Lost links being connected again, each in a task of its own.
pub struct Reconnector {
    means: Means,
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
            means: Means {
                transport,
                tocs,
                estimate,
                health,
                params,
            },
            tasks: JoinSet::new(),
            tx,
            rx,
        }
    }

    /// Starts reconnecting flyer `k` (of `spec`) for up to `window`.
    pub fn start(&mut self, k: usize, spec: MissionCrazyflie, window: Duration) {
        let span = tracing::info_span!("reconnect", drone = %spec.name);
        let target = Target {
            k,
            spec,
            means: self.means.clone(),
        };
        let tx = self.tx.clone();
        let task = async move {
            match target.again(window).await {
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

/// Time allowed to set a restarted firmware's parameters again (each write waits up to 2 s).
const PARAMS_TIME: Duration = Duration::from_secs(5);

/// One drone to bring back: flyer `k`, of `spec`.
struct Target {
    k: usize,
    spec: MissionCrazyflie,
    means: Means,
}

impl Target {
    /// Probes the drone and, once it answers, attempts to bring it back, until `window` is
    /// over. Whether its firmware restarted is judged against its last sample before the
    /// loss, taken once: a failed attempt may already have put a sample of the new firmware
    /// in its place.
    async fn again(&self, window: Duration) -> Option<Back> {
        let deadline = Instant::now() + window;
        let before = self.means.estimate.latest(self.spec.object);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            // An attempt has the rest of the window: a drone that stops answering again ends
            // it sooner, its link declared dead (no acknowledgement for a second).
            if self.means.transport.answers(&self.spec.uri).await {
                match timeout(left, self.attempt(left)).await {
                    Ok(Ok((linked, after))) => {
                        let rebooted = before.is_some_and(|b| restarted(b.source_ms, after));
                        if rebooted {
                            self.set_again(&linked, before).await;
                        }
                        return Some(Back {
                            k: self.k,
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

    /// A restarted firmware's parameters, set again, its Kalman filter started where the
    /// drone was last seen (on the floor: a drone that was up fell).
    async fn set_again(&self, linked: &Linked, before: Option<Sample>) {
        warn!("its firmware restarted while out of reach: setting its parameters again");
        let start = self.spec.initial_position;
        let at = before.map_or(start, |s| nalgebra::Vector3::new(s.p.x, s.p.y, start.z));
        let apply = self.means.params.apply_at(&self.spec, &linked.cf, at);
        match timeout(PARAMS_TIME, apply).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => warn!("cannot set its parameters again: {e}"),
            Err(_) => warn!("its parameters not set again within {PARAMS_TIME:?}"),
        }
    }

    /// One attempt: the link, crazyflie-lib, the logs, and the first reading of each.
    /// Returns the connection and the firmware timestamp of its first sample.
    async fn attempt(&self, wait: Duration) -> Result<(Linked, u32), FlightError> {
        let (spec, m) = (&self.spec, &self.means);
        let linked = link_up(spec, &m.transport, &m.tocs, wait).await?;
        let since = Instant::now();
        m.estimate
            .attach(spec.object, &spec.name, &linked.cf)
            .await?;
        m.health.attach(self.k, &spec.name, &linked.cf).await?;
        loop {
            let fresh = m
                .estimate
                .latest(spec.object)
                .filter(|s| s.received >= since);
            if let Some(s) = fresh
                && m.health.get(self.k).is_some()
            {
                return Ok((linked, s.source_ms));
            }
            sleep(Duration::from_millis(10)).await;
        }
    }
}
