//! Connecting: every Crazyflie of a mission in parallel (each within the connect timeout,
//! a missing one flown without when the mission says so), and its firmware parameters.

use std::sync::Arc;
use std::time::Duration;

use crazyflie_lib::{Crazyflie, Value};
use tokio::task::JoinSet;
use tokio::time::{Instant, timeout};
use tracing::{info, warn};

use super::flight::{FlightError, FlightOptions};
use super::toc_cache::DiskTocCache;
use super::transport::{Transport, TransportError};
use crate::mission::{Crazyflie as MissionCrazyflie, Mission, OnMissing};

/// A connected Crazyflie.
pub struct Flyer {
    /// What the mission says of it.
    pub spec: MissionCrazyflie,
    /// crazyflie-lib's handle.
    pub cf: Arc<Crazyflie>,
    /// The same link as `cf`'s, for its status and statistics.
    pub link: Arc<crazyflie_lib::crazyflie_link::Connection>,
}

/// The connected Crazyflies (mission order) and those that did not connect (flown without).
pub type Connected = (Vec<Flyer>, Vec<(MissionCrazyflie, FlightError)>);

/// Connects every Crazyflie of `mission` in parallel. A drone that fails (or whose connect
/// task panics) stops the flight, or with `on_missing = "fly-without"` is flown without.
pub async fn connect_all(
    mission: &Mission,
    transport: &Arc<Transport>,
    opts: &FlightOptions,
) -> Result<Connected, FlightError> {
    let mut set = JoinSet::new();
    let mut tasks = std::collections::HashMap::new();
    for (k, spec) in mission.crazyflies().into_iter().enumerate() {
        let span = tracing::info_span!("connect", drone = %spec.name);
        let cache = opts.toc_cache.clone();
        let attempt = connect_one(spec.clone(), transport.clone(), cache, opts.connect_timeout);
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
            f.cf.disconnect().await;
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
    cache: Option<std::path::PathBuf>,
    wait: Duration,
) -> Result<Flyer, FlightError> {
    let err = |detail: String| FlightError::Connect {
        name: spec.name.clone(),
        detail,
    };
    let attempt = async {
        let (link, stats) = super::transport::share(transport.open(&spec.uri).await?);
        let cf = match cache {
            Some(dir) => Crazyflie::connect_from_link(link, DiskTocCache::new(dir)).await,
            None => Crazyflie::connect_from_link(link, crazyflie_lib::NoTocCache).await,
        };
        cf.map(|cf| (cf, stats)).map_err(|e| err(e.to_string()))
    };
    let (cf, link) = match timeout(wait, attempt).await {
        Ok(r) => r?,
        Err(_) => return Err(err(format!("no answer within {:.1} s", wait.as_secs_f64()))),
    };
    Ok(Flyer {
        spec,
        cf: Arc::new(cf),
        link,
    })
}

/// Connects every Crazyflie of `mission` (in parallel, as a flight does) and disconnects
/// again: how many connected, and how long connecting took (not disconnecting).
pub async fn connect_only(
    mission: &Mission,
    transport: Arc<Transport>,
    opts: &FlightOptions,
) -> Result<(usize, Duration), FlightError> {
    let start = Instant::now();
    let (flyers, _) = connect_all(mission, &transport, opts).await?;
    let took = start.elapsed();
    let count = flyers.len();
    let mut set = JoinSet::new();
    for f in flyers {
        set.spawn(async move { f.cf.disconnect().await });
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
    for f in flyers {
        set_param(f, "stabilizer.estimator", 2u8).await?;
        set_param(f, "stabilizer.controller", opts.output.controller()).await?;
        let p = f.spec.initial_position;
        set_param(f, "kalman.initialX", p.x as f32).await?;
        set_param(f, "kalman.initialY", p.y as f32).await?;
        set_param(f, "kalman.initialZ", p.z as f32).await?;
        for (name, value) in &mission.station.params {
            write_param(f, name, ParamValue::Lossy(*value)).await?;
        }
        set_param(f, "kalman.resetEstimation", 1u8).await?;
    }
    Ok(())
}

/// How a parameter is written: in its own type, or converted from a number.
enum ParamValue {
    Typed(Value),
    Lossy(f64),
}

async fn set_param(f: &Flyer, name: &str, value: impl Into<Value>) -> Result<(), FlightError> {
    write_param(f, name, ParamValue::Typed(value.into())).await
}

/// Writes a parameter, refusing read-only ones up front (the firmware would never answer,
/// and crazyflie-lib would wait for ever) and giving up after 2 s.
async fn write_param(f: &Flyer, name: &str, value: ParamValue) -> Result<(), FlightError> {
    let err = |detail: String| FlightError::Param {
        name: f.spec.name.clone(),
        param: name.to_string(),
        detail,
    };
    if !f
        .cf
        .param
        .is_writable(name)
        .map_err(|e| err(e.to_string()))?
    {
        return Err(err("read-only".into()));
    }
    let write = async {
        match value {
            ParamValue::Typed(v) => f.cf.param.set(name, v).await,
            ParamValue::Lossy(x) => f.cf.param.set_lossy(name, x).await,
        }
    };
    match timeout(Duration::from_secs(2), write).await {
        Ok(r) => r.map_err(|e| err(e.to_string())),
        Err(_) => Err(err("no answer within 2 s".into())),
    }
}
