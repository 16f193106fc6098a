//! Connecting: every Crazyflie of a mission in parallel (each within the connect timeout,
//! a missing one flown without when the mission says so), and its firmware parameters.

use std::sync::Arc;
use std::time::Duration;

use crazyflie_lib::{Crazyflie, Value};
use tokio::task::JoinSet;
use tokio::time::{Instant, timeout};
use tracing::{info, warn};

use super::flight::{FlightError, FlightOptions};
use super::toc_cache::TocStore;
use super::transport::{Transport, TransportError};
use crate::mission::{Crazyflie as MissionCrazyflie, Mission, OnMissing};

/// One connection to a Crazyflie: crazyflie-lib's handle and its link.
#[derive(Clone)]
pub struct Linked {
    /// crazyflie-lib's handle.
    pub cf: Arc<Crazyflie>,
    /// The same link as `cf`'s, for its status and statistics.
    pub link: Arc<crazyflie_lib::crazyflie_link::Connection>,
}

/// A drone's current connection, shared by everything that talks to it (the flight, the
/// keepalive, the pings): replaced when a lost link is reconnected.
#[derive(Clone)]
pub struct LinkCell(Arc<std::sync::RwLock<Linked>>);

impl LinkCell {
    /// The current connection.
    pub fn get(&self) -> Linked {
        // A panic elsewhere must not cut the drone off: read even if poisoned.
        self.0.read().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Puts `new` in place of the current connection; returns the old one.
    pub fn replace(&self, new: Linked) -> Linked {
        let mut l = self.0.write().unwrap_or_else(|p| p.into_inner());
        std::mem::replace(&mut *l, new)
    }
}

/// A connected Crazyflie.
pub struct Flyer {
    /// What the mission says of it.
    pub spec: MissionCrazyflie,
    cell: LinkCell,
}

impl Flyer {
    /// A drone of `spec` connected by `linked`.
    pub fn new(spec: MissionCrazyflie, linked: Linked) -> Flyer {
        Flyer {
            spec,
            cell: LinkCell(Arc::new(std::sync::RwLock::new(linked))),
        }
    }

    /// crazyflie-lib's handle on its current connection.
    pub fn cf(&self) -> Arc<Crazyflie> {
        self.cell.get().cf
    }

    /// Its current link, for its status and statistics.
    pub fn link(&self) -> Arc<crazyflie_lib::crazyflie_link::Connection> {
        self.cell.get().link
    }

    /// Puts `new` in place of its connection (a lost link reconnected); the old link is
    /// dead, its crazyflie-lib tasks are ended in the background.
    pub fn reconnected(&self, new: Linked) {
        let old = self.cell.replace(new);
        tokio::spawn(async move { old.cf.disconnect().await });
    }

    /// Its connection, shared (for tasks that outlive a reconnection).
    pub fn cell(&self) -> LinkCell {
        self.cell.clone()
    }
}

/// The connected Crazyflies (mission order) and those that did not connect (flown without).
pub type Connected = (Vec<Flyer>, Vec<(MissionCrazyflie, FlightError)>);

/// Connects every Crazyflie of `mission` in parallel. A drone that fails (or whose connect
/// task panics) stops the flight, or with `on_missing = "fly-without"` is flown without.
///
/// When the run knows no TOC yet, the first Crazyflie connects alone and the others start
/// once it is done (connected or not), each with its own timeout: a stock firmware's TOCs
/// hold about 900 entries, each a round trip, and drones of one firmware share them, so one
/// cold download and warm connects for the rest beat every drone fetching the same TOCs
/// over a shared dongle at once.
pub async fn connect_all(
    mission: &Mission,
    transport: &Arc<Transport>,
    opts: &FlightOptions,
    tocs: &TocStore,
) -> Result<Connected, FlightError> {
    let mut set = JoinSet::new();
    let mut tasks = std::collections::HashMap::new();
    let (lead_done, lead) = tokio::sync::watch::channel(!tocs.is_empty());
    let mut lead_done = Some(lead_done);
    for (k, spec) in mission.crazyflies().into_iter().enumerate() {
        let span = tracing::info_span!("connect", drone = %spec.name);
        let attempt = connect_one(
            spec.clone(),
            transport.clone(),
            tocs.clone(),
            opts.connect_timeout,
        );
        let (done, mut after) = (lead_done.take(), lead.clone());
        let attempt = async move {
            if done.is_none() {
                // The lead's end, or its task gone (a panic): either way, go.
                let _ = after.wait_for(|d| *d).await;
            }
            let r = attempt.await;
            if let Some(d) = done {
                let _ = d.send(true);
            }
            r
        };
        let task = set.spawn(tracing::Instrument::instrument(attempt, span));
        tasks.insert(task.id(), (k, spec));
    }
    let mut flyers: Vec<(usize, Flyer)> = Vec::new();
    let mut first_error = None;
    let mut missing = Vec::new();
    while let Some(joined) = set.join_next_with_id().await {
        let (id, r) = match joined {
            Ok((id, r)) => (id, r),
            Err(e) => (
                e.id(),
                Err(FlightError::Connect {
                    name: String::new(),
                    detail: format!("the connect task failed: {e}"),
                }),
            ),
        };
        let Some((k, spec)) = tasks.remove(&id) else {
            continue;
        };
        match r {
            Ok(f) => {
                info!(drone = %spec.name, uri = %spec.uri, "connected");
                flyers.push((k, f));
            }
            Err(e) => {
                let e = match e {
                    FlightError::Connect { name, detail } if name.is_empty() => {
                        FlightError::Connect {
                            name: spec.name.clone(),
                            detail,
                        }
                    }
                    e => e,
                };
                warn!(drone = %spec.name, "{e}");
                if mission.station.on_missing == OnMissing::FlyWithout
                    && !matches!(e, FlightError::Transport(TransportError::NoRadio { .. }))
                {
                    missing.push((spec, e));
                } else if first_error.as_ref().is_none_or(|(j, _)| k < *j) {
                    // Report the first failing Crazyflie in mission order, whatever finished
                    // first.
                    first_error = Some((k, e));
                }
            }
        }
    }
    if let Some((_, e)) = first_error {
        for (_, f) in flyers {
            f.cf().disconnect().await;
        }
        return Err(e);
    }
    flyers.sort_by_key(|(k, _)| *k);
    missing.sort_by_key(|(s, _)| s.object);
    Ok((flyers.into_iter().map(|(_, f)| f).collect(), missing))
}

/// Opens one Crazyflie's link and connects crazyflie-lib over it, within the connect timeout.
async fn connect_one(
    spec: MissionCrazyflie,
    transport: Arc<Transport>,
    tocs: TocStore,
    wait: Duration,
) -> Result<Flyer, FlightError> {
    let linked = link_up(&spec, &transport, &tocs, wait).await?;
    Ok(Flyer::new(spec, linked))
}

/// Opens `spec`'s link (within `wait`) and connects crazyflie-lib over it (its TOCs from
/// `tocs` when they are there). It fails when the Crazyflie stays silent for `wait` (from the
/// start, or since it last answered) or the connect has taken [`LONGEST_CONNECT`] times
/// `wait`: crazyflie-lib fetches a TOC one entry per round trip, so a cold connect of a
/// stock firmware (about 900 entries) over a slow link takes longer than `wait` while
/// answering all along. A connect that does not finish is dropped.
pub async fn link_up(
    spec: &MissionCrazyflie,
    transport: &Transport,
    tocs: &TocStore,
    wait: Duration,
) -> Result<Linked, FlightError> {
    let err = |detail: String| FlightError::Connect {
        name: spec.name.clone(),
        detail,
    };
    let silent = || err(format!("no answer within {:.1} s", wait.as_secs_f64()));
    let opened = match timeout(wait, transport.open(&spec.uri)).await {
        Ok(link) => link?,
        Err(_) => return Err(silent()),
    };
    let (link, stats, heard) = super::transport::share(opened);
    let attempt = Crazyflie::connect_from_link(link, tocs.clone());
    tokio::pin!(attempt);
    let start = Instant::now();
    loop {
        let now = Instant::now();
        let next = match connect_wait(start, heard.at(), now, wait) {
            ConnectWait::Until(t) => t,
            ConnectWait::Silent => return Err(silent()),
            ConnectWait::TooLong => {
                let took = now.saturating_duration_since(start).as_secs_f64();
                return Err(err(format!(
                    "still connecting after {took:.1} s (answering, but too slowly)"
                )));
            }
        };
        tokio::select! {
            r = &mut attempt => {
                return r
                    .map(|cf| Linked {
                        cf: Arc::new(cf),
                        link: stats,
                    })
                    .map_err(|e| err(e.to_string()));
            }
            _ = tokio::time::sleep_until(next) => {}
        }
    }
}

/// How many connect timeouts a connect that keeps answering may take in all.
pub const LONGEST_CONNECT: u32 = 6;

/// What a connect started at `start`, whose Crazyflie last answered at `heard`, does at
/// `now` with the connect timeout `wait`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConnectWait {
    /// Goes on, to be judged again at this instant.
    Until(Instant),
    /// Fails: nothing heard for `wait`.
    Silent,
    /// Fails: answering, but not done in [`LONGEST_CONNECT`] times `wait`.
    TooLong,
}

/// The verdict on a connect in progress ([`ConnectWait`]).
pub fn connect_wait(
    start: Instant,
    heard: Option<Instant>,
    now: Instant,
    wait: Duration,
) -> ConnectWait {
    let last = heard.map_or(start, |h| h.max(start));
    // A huge timeout saturates (a century is never).
    let far = Duration::from_secs(100 * 365 * 86_400);
    let after = |t: Instant, d: Duration| t.checked_add(d.min(far)).unwrap_or(t + far);
    let silent_at = after(last, wait);
    let cap = after(start, wait.saturating_mul(LONGEST_CONNECT));
    if now >= cap {
        ConnectWait::TooLong
    } else if now >= silent_at {
        ConnectWait::Silent
    } else {
        ConnectWait::Until(silent_at.min(cap))
    }
}

/// Connects every Crazyflie of `mission` (in parallel, as a flight does) and disconnects
/// again: how many connected, and how long connecting took (not disconnecting).
pub async fn connect_only(
    mission: &Mission,
    transport: Arc<Transport>,
    opts: &FlightOptions,
) -> Result<(usize, Duration), FlightError> {
    let start = Instant::now();
    let tocs = TocStore::new(opts.toc_cache.as_deref());
    let (flyers, _) = connect_all(mission, &transport, opts, &tocs).await?;
    let took = start.elapsed();
    let count = flyers.len();
    let mut set = JoinSet::new();
    for f in flyers {
        set.spawn(async move { f.cf().disconnect().await });
    }
    while set.join_next().await.is_some() {}
    Ok((count, took))
}

/// The firmware parameters of a flight: the estimator, the controller the output mode
/// needs, a Kalman reset at the mission's initial position, and the mission's own.
pub async fn apply_params(
    flyers: &[Flyer],
    mission: &Mission,
    opts: &FlightOptions,
) -> Result<(), FlightError> {
    let params = Params::of(mission, opts);
    for f in flyers {
        params.apply(&f.spec, &f.cf()).await?;
    }
    Ok(())
}

/// What every drone's firmware is set to before take-off (and again after it restarted).
#[derive(Debug, Clone)]
pub struct Params {
    controller: u8,
    station: Vec<(String, f64)>,
}

impl Params {
    /// The parameters of `mission` flown with `opts`.
    pub fn of(mission: &Mission, opts: &FlightOptions) -> Params {
        Params {
            controller: opts.output.controller(),
            station: mission.station.params.clone(),
        }
    }

    /// Sets them on `cf`, the drone of `spec`: the estimator, the controller, the Kalman
    /// filter's initial position (its start) and a reset there, and the mission's own.
    pub async fn apply(&self, spec: &MissionCrazyflie, cf: &Crazyflie) -> Result<(), FlightError> {
        self.apply_at(spec, cf, spec.initial_position).await
    }

    /// [`Params::apply`], the Kalman filter started at `p` instead of the drone's start.
    pub async fn apply_at(
        &self,
        spec: &MissionCrazyflie,
        cf: &Crazyflie,
        p: nalgebra::Vector3<f64>,
    ) -> Result<(), FlightError> {
        let w = Writer {
            drone: &spec.name,
            cf,
        };
        w.set("stabilizer.estimator", 2u8).await?;
        w.set("stabilizer.controller", self.controller).await?;
        w.set("kalman.initialX", p.x as f32).await?;
        w.set("kalman.initialY", p.y as f32).await?;
        w.set("kalman.initialZ", p.z as f32).await?;
        for (name, value) in &self.station {
            w.write(name, ParamValue::Lossy(*value)).await?;
        }
        w.set("kalman.resetEstimation", 1u8).await
    }
}

/// How a parameter is written: in its own type, or converted from a number.
enum ParamValue {
    Typed(Value),
    Lossy(f64),
}

/// Writes one drone's parameters.
struct Writer<'a> {
    drone: &'a str,
    cf: &'a Crazyflie,
}

impl Writer<'_> {
    async fn set(&self, name: &str, value: impl Into<Value>) -> Result<(), FlightError> {
        self.write(name, ParamValue::Typed(value.into())).await
    }

    /// Writes a parameter, refusing read-only ones up front (the firmware would never
    /// answer, and crazyflie-lib would wait for ever) and giving up after 2 s.
    async fn write(&self, name: &str, value: ParamValue) -> Result<(), FlightError> {
        let err = |detail: String| FlightError::Param {
            name: self.drone.to_string(),
            param: name.to_string(),
            detail,
        };
        let cf = self.cf;
        if !cf.param.is_writable(name).map_err(|e| err(e.to_string()))? {
            return Err(err("read-only".into()));
        }
        let write = async {
            match value {
                ParamValue::Typed(v) => cf.param.set(name, v).await,
                ParamValue::Lossy(x) => cf.param.set_lossy(name, x).await,
            }
        };
        match timeout(Duration::from_secs(2), write).await {
            Ok(r) => r.map_err(|e| err(e.to_string())),
            Err(_) => Err(err("no answer within 2 s".into())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_connect_fails_on_silence_or_when_it_has_taken_too_long_not_while_it_hears() {
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let wait = Duration::from_secs(10);
        assert_eq!(
            connect_wait(t0, None, at(1.0), wait),
            ConnectWait::Until(at(10.0))
        );
        assert_eq!(connect_wait(t0, None, at(10.0), wait), ConnectWait::Silent);
        // Answering all along: on past the timeout.
        assert_eq!(
            connect_wait(t0, Some(at(14.0)), at(15.0), wait),
            ConnectWait::Until(at(24.0))
        );
        assert_eq!(
            connect_wait(t0, Some(at(14.0)), at(24.5), wait),
            ConnectWait::Silent
        );
        // ... but not for ever.
        assert_eq!(
            connect_wait(t0, Some(at(55.0)), at(56.0), wait),
            ConnectWait::Until(at(60.0))
        );
        assert_eq!(
            connect_wait(t0, Some(at(59.9)), at(60.0), wait),
            ConnectWait::TooLong
        );
    }
}
