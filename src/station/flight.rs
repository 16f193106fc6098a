//! Flying a mission: connect every Crazyflie in parallel, apply the firmware parameters, check
//! that each can fly, take off with the high-level commander, run the law phase (every tick:
//! the latest sample of every drone and obstacle into the law, each u into a setpoint of the
//! output mode), then hand back to the high-level commander and land. The clock is tokio's:
//! real for flights, paused (virtual) for fast dry runs.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use crazyflie_lib::crazyflie_link::ConnectionStatus;
use crazyflie_lib::subsystems::log::LogPeriod;
use crazyflie_lib::{Crazyflie, Value};
use nalgebra::Vector3;
use serde::Serialize;
use tokio::task::JoinSet;
use tokio::time::{Instant, MissedTickBehavior, sleep, timeout};
use tracing::{info, warn};

use super::events::{EventKind, FinalState, FlightOutcome, SafetyEvent};
use super::guard::{Airborne, Failure, guarded};
use super::output::{self, AccelLimits, OutputMode, ReferenceState, ThrustMap};
use super::position::{OnboardEstimate, PositionError, PositionSource, Sample};
use super::rules::{DroneStatus as Status, Rules};
use super::toc_cache::DiskTocCache;
use super::transport::{Transport, TransportError};
use crate::foxglove::{self, SCENE_TOPIC, SceneObject};
use crate::law::{Command, DroneState, LawError, Snapshot, Workspace};
use crate::metrics::FlightMetrics;
use crate::mission::{Crazyflie as MissionCrazyflie, Mission, OnMissing};
use crate::separation::{FilterStatus, SeparationSummary, Stage};

/// How to fly.
#[derive(Debug, Clone)]
pub struct FlightOptions {
    /// Output mode.
    pub output: OutputMode,
    /// Time allowed to connect each Crazyflie.
    pub connect_timeout: Duration,
    /// Folder of the TOC cache (None: no cache).
    pub toc_cache: Option<std::path::PathBuf>,
    /// Lowest battery voltage to take off with, V.
    pub min_battery: f64,
    /// Packets per second one radio carries (both directions): the pre-flight budget check.
    pub radio_budget: f64,
    /// Largest Kalman position variance to take off with, m^2.
    pub max_variance: f64,
    /// Time allowed for the pre-flight checks to pass.
    pub preflight_timeout: Duration,
    /// Thrust map of the attitude mode.
    pub thrust: ThrustMap,
    /// What the airframe can do: commands beyond are clipped (and counted).
    pub limits: AccelLimits,
    /// Full-state mode: time constants (horizontal, vertical) with which the reference is
    /// pulled towards the measured state, s. Short horizontally, so that the reference cannot
    /// run away from a drone that lags behind it (tilting takes time); long vertically, so
    /// that the onboard controller's integral corrects a thrust bias the law alone would
    /// leave (its common mode is soft).
    pub reference_tau: (f64, f64),
    /// The flight's recording, if any.
    pub recorder: Option<Arc<std::sync::Mutex<crate::record::Recorder>>>,
    /// Where to record the wall-clock processing time of every law tick, µs (benchmarks).
    pub tick_times: Option<Arc<std::sync::Mutex<Vec<f64>>>>,
    /// Operator commands (Ctrl-C), if any.
    pub operator: Option<tokio::sync::watch::Receiver<Operator>>,
    /// Where the flight is reported, if anywhere.
    pub progress: Option<tokio::sync::watch::Sender<Progress>>,
    /// Velocity mode: acceleration per m/s of velocity error of the onboard velocity loop
    /// (the firmware PID's, about 4 /s); the setpoint is v + u / gain.
    pub velocity_gain: f64,
}

impl Default for FlightOptions {
    fn default() -> Self {
        FlightOptions {
            output: OutputMode::FullState,
            connect_timeout: Duration::from_secs(10),
            toc_cache: None,
            min_battery: 3.7,
            radio_budget: 1000.0,
            max_variance: 1e-3,
            preflight_timeout: Duration::from_secs(10),
            thrust: ThrustMap::default(),
            limits: AccelLimits::default(),
            velocity_gain: 4.0,
            reference_tau: (0.1, 2.0),
            operator: None,
            progress: None,
            tick_times: None,
            recorder: None,
        }
    }
}

/// Why a flight could not be flown.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// A link could not be opened.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A Crazyflie did not finish connecting.
    #[error("{name}: {detail}")]
    Connect {
        /// The drone.
        name: String,
        /// Why.
        detail: String,
    },
    /// A parameter could not be set.
    #[error("{name}: cannot set {param}: {detail}")]
    Param {
        /// The drone.
        name: String,
        /// The parameter.
        param: String,
        /// Why.
        detail: String,
    },
    /// The drones on one radio need more packets per second than it carries.
    #[error(
        "radio {radio}: {drones} drones need about {needed:.0} packets/s (setpoints, position and health logs), more than its {budget:.0}: spread them over more radios or lower phases.law.rate_hz"
    )]
    RadioBudget {
        /// The radio (dongle index, or the UDP endpoint).
        radio: String,
        /// Drones on it.
        drones: usize,
        /// Packets per second they need.
        needed: f64,
        /// What it carries.
        budget: f64,
    },
    /// A pre-flight check failed.
    #[error("{name}: pre-flight check `{check}` failed: {detail}")]
    Preflight {
        /// The drone.
        name: String,
        /// The check.
        check: &'static str,
        /// By how much.
        detail: String,
    },
    /// The positioning system could not start.
    #[error(transparent)]
    Position(#[from] PositionError),
    /// The law refused a snapshot.
    #[error(transparent)]
    Law(#[from] LawError),
    /// The flight panicked (a bug); the drones in the air were sent a land.
    #[error("the flight stopped on a bug ({detail}); every drone in the air was sent a land")]
    Panic {
        /// The panic's message.
        detail: String,
    },
    /// A command could not be sent.
    #[error("{name}: link lost: {detail}")]
    Link {
        /// The drone.
        name: String,
        /// Why.
        detail: String,
    },
}

/// What happened, for the operator and the report.
#[derive(Debug, Clone, Serialize)]
pub struct FlightSummary {
    /// Mission name.
    pub mission: String,
    /// Output mode.
    pub output: String,
    /// Crazyflies connected.
    pub connected: usize,
    /// Law ticks run.
    pub ticks: u64,
    /// Distances, formation errors, speeds over the law phase.
    #[serde(flatten)]
    pub metrics: FlightMetrics,
    /// Lowest battery voltage seen, V.
    pub lowest_battery_v: f64,
    /// Commands clipped to the airframe's limits (drone-ticks).
    pub saturated_commands: u64,
    /// Safety events, in order.
    pub safety_events: Vec<SafetyEvent>,
    /// Where each drone of the mission is at the end, by name.
    pub final_state: BTreeMap<String, FinalState>,
    /// How the run ended (its exit status: [`FlightOutcome::exit_code`]).
    pub outcome: FlightOutcome,
    /// What the separation filter did.
    pub separation: SeparationSummary,
}

struct Flyer {
    spec: MissionCrazyflie,
    cf: Arc<Crazyflie>,
    /// The same link as `cf`'s, for its statistics.
    link: Arc<crazyflie_lib::crazyflie_link::Connection>,
}

async fn connect_all(
    mission: &Mission,
    transport: &Arc<Transport>,
    opts: &FlightOptions,
) -> Result<(Vec<Flyer>, Vec<(MissionCrazyflie, FlightError)>), FlightError> {
    let mut set = JoinSet::new();
    for (k, spec) in mission.crazyflies().into_iter().enumerate() {
        let (transport, cache, wait) = (
            transport.clone(),
            opts.toc_cache.clone(),
            opts.connect_timeout,
        );
        let span = tracing::info_span!("connect", drone = %spec.name);
        set.spawn(tracing::Instrument::instrument(
            async move {
                let name = spec.name.clone();
                let attempt = async {
                    let (link, stats) = super::transport::share(transport.open(&spec.uri).await?);
                    let cf = match cache {
                        Some(dir) => {
                            Crazyflie::connect_from_link(link, DiskTocCache::new(dir)).await
                        }
                        None => Crazyflie::connect_from_link(link, crazyflie_lib::NoTocCache).await,
                    };
                    cf.map(|cf| (cf, stats)).map_err(|e| FlightError::Connect {
                        name: name.clone(),
                        detail: e.to_string(),
                    })
                };
                let r = match timeout(wait, attempt).await {
                    Ok(r) => r,
                    Err(_) => Err(FlightError::Connect {
                        name: name.clone(),
                        detail: format!("no answer within {:.1} s", wait.as_secs_f64()),
                    }),
                };
                (k, spec, r)
            },
            span,
        ));
    }
    let mut flyers: Vec<(usize, Flyer)> = Vec::new();
    let mut first_error = None;
    let mut missing = Vec::new();
    while let Some(joined) = set.join_next().await {
        let Ok((k, spec, r)) = joined else { continue };
        match r {
            Ok((cf, link)) => {
                info!(drone = %spec.name, uri = %spec.uri, "connected");
                flyers.push((
                    k,
                    Flyer {
                        spec,
                        cf: Arc::new(cf),
                        link,
                    },
                ));
            }
            Err(e) => {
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

/// Battery voltage, supervisor.info and the largest Kalman position variance of one drone.
type HealthSample = (f64, u16, f64);

/// Battery, supervisor and Kalman health of every Crazyflie, logged at 10 Hz.
struct Health {
    slots: Arc<Vec<std::sync::Mutex<Option<HealthSample>>>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Drop for Health {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

impl Health {
    async fn start(flyers: &[Flyer]) -> Result<Self, FlightError> {
        let slots: Arc<Vec<std::sync::Mutex<Option<HealthSample>>>> = Arc::new(
            (0..flyers.len())
                .map(|_| std::sync::Mutex::new(None))
                .collect(),
        );
        let mut tasks = Vec::new();
        for (k, f) in flyers.iter().enumerate() {
            let err = |e: crazyflie_lib::Error| FlightError::Connect {
                name: f.spec.name.clone(),
                detail: format!("cannot log battery and estimator health: {e}"),
            };
            let mut block = f.cf.log.create_block().await.map_err(err)?;
            for v in [
                "pm.vbat",
                "supervisor.info",
                "kalman.varX",
                "kalman.varY",
                "kalman.varZ",
            ] {
                block.add_variable(v).await.map_err(err)?;
            }
            let stream = block
                .start(LogPeriod::from_millis(100).map_err(err)?)
                .await
                .map_err(err)?;
            let slots = slots.clone();
            tasks.push(tokio::spawn(async move {
                let num = |v: Option<&Value>| match v {
                    Some(Value::F32(x)) => *x as f64,
                    Some(Value::U16(x)) => *x as f64,
                    _ => f64::NAN,
                };
                while let Ok(d) = stream.next().await {
                    let var = ["kalman.varX", "kalman.varY", "kalman.varZ"]
                        .iter()
                        .map(|n| num(d.data.get(*n)))
                        .fold(0.0, f64::max);
                    if let Ok(mut s) = slots[k].lock() {
                        *s = Some((
                            num(d.data.get("pm.vbat")),
                            num(d.data.get("supervisor.info")) as u16,
                            var,
                        ));
                    }
                }
            }));
        }
        Ok(Health { slots, tasks })
    }

    fn get(&self, k: usize) -> Option<HealthSample> {
        self.slots.get(k)?.lock().ok().and_then(|s| *s)
    }
}

/// Waits until every Crazyflie passes the pre-flight checks, or names the first that fails.
async fn preflight(
    flyers: &[Flyer],
    health: &Health,
    source: &dyn PositionSource,
    geofence: Option<(Vector3<f64>, Vector3<f64>)>,
    opts: &FlightOptions,
) -> Result<(), FlightError> {
    let deadline = Instant::now() + opts.preflight_timeout;
    loop {
        let mut failing = None;
        for (k, f) in flyers.iter().enumerate() {
            let name = f.spec.name.clone();
            let failure = match (health.get(k), source.latest(f.spec.object)) {
                (None, _) => Some(("telemetry", "no battery and estimator log yet".to_string())),
                (_, None) => Some((
                    "position estimate present",
                    "no position sample yet".to_string(),
                )),
                (Some((vbat, info, var)), Some(s)) => {
                    // NaN readings fail the checks.
                    if vbat.is_nan() || vbat < opts.min_battery {
                        Some((
                            "battery",
                            format!("{vbat:.2} V, below {:.2} V", opts.min_battery),
                        ))
                    } else if info & super::supervisor::CAN_FLY == 0 {
                        Some((
                            "supervisor can fly",
                            format!(
                                "supervisor.info = {info:#06x} ({})",
                                super::supervisor::flags(info).join(", ")
                            ),
                        ))
                    } else if var.is_nan() || var > opts.max_variance {
                        Some((
                            "position settled",
                            format!("variance {var:.2e} m^2 above {:.1e}", opts.max_variance),
                        ))
                    } else if let Some((lo, hi)) = geofence
                        && (0..3).any(|k| s.p[k] < lo[k] || s.p[k] > hi[k])
                    {
                        Some((
                            "inside the geofence",
                            format!(
                                "estimate ({:.2}, {:.2}, {:.2}) is outside it",
                                s.p.x, s.p.y, s.p.z
                            ),
                        ))
                    } else if (s.p - f.spec.initial_position).norm() > 0.5 {
                        Some((
                            "at its start",
                            format!(
                                "estimate ({:.2}, {:.2}, {:.2}) is {:.2} m from the mission's initial position",
                                s.p.x,
                                s.p.y,
                                s.p.z,
                                (s.p - f.spec.initial_position).norm()
                            ),
                        ))
                    } else {
                        None
                    }
                }
            };
            if let Some((check, detail)) = failure {
                failing = Some((name, check, detail));
                break;
            }
        }
        match failing {
            None => return Ok(()),
            Some((name, check, detail)) if Instant::now() >= deadline => {
                return Err(FlightError::Preflight {
                    name,
                    check,
                    detail,
                });
            }
            Some(_) => sleep(Duration::from_millis(100)).await,
        }
    }
}

fn link_err(f: &Flyer) -> impl Fn(crazyflie_lib::Error) -> FlightError + '_ {
    move |e| FlightError::Link {
        name: f.spec.name.clone(),
        detail: e.to_string(),
    }
}

/// Records `msg` on `topic` at the flight's time; a recording that fails is reported once and
/// then left alone (the flight goes on, and what is written stays readable).
fn record<T: Serialize>(opts: &FlightOptions, start: Instant, topic: &'static str, msg: &T) {
    let t = Instant::now().saturating_duration_since(start).as_nanos() as u64;
    record_at(opts, t, topic, msg);
}

/// Records `msg` on `topic` at `log_time` ns of the flight.
fn record_at<T: Serialize>(opts: &FlightOptions, log_time: u64, topic: &'static str, msg: &T) {
    let Some(rec) = &opts.recorder else { return };
    let Ok(mut r) = rec.lock() else { return };
    if let Err(e) = r.write(topic, log_time, msg) {
        warn!("recording stopped: {e}");
    }
}

/// Records on `/safety` the summary's events from `*recorded` on, and moves `*recorded`
/// past them.
fn record_safety(
    opts: &FlightOptions,
    start: Instant,
    summary: &FlightSummary,
    recorded: &mut usize,
) {
    for e in summary.safety_events.get(*recorded..).unwrap_or_default() {
        record(opts, start, "/safety", e);
    }
    *recorded = summary.safety_events.len();
}

/// Records every position sample that arrived since the last call on `/position`, each at
/// its receive time.
fn record_positions(
    opts: &FlightOptions,
    start: Instant,
    source: &dyn PositionSource,
    names: &[String],
    buf: &mut Vec<(usize, Sample)>,
) {
    let Some(rec) = &opts.recorder else { return };
    buf.clear();
    source.drain_new(buf);
    let Ok(mut r) = rec.lock() else { return };
    for (k, s) in buf.iter() {
        let at = s.received.saturating_duration_since(start);
        let msg = PositionRecord {
            name: names.get(*k).map_or("?", String::as_str),
            // The firmware logs f32: print them as such (exact, and half the digits).
            p: [s.p.x as f32, s.p.y as f32, s.p.z as f32],
            v: [s.v.x as f32, s.v.y as f32, s.v.z as f32],
            firmware_ms: s.source_ms,
            received_s: at.as_secs_f64(),
        };
        if let Err(e) = r.write("/position", at.as_nanos() as u64, &msg) {
            warn!("recording stopped: {e}");
            return;
        }
    }
}

/// A `/position` record.
#[derive(Debug, Serialize)]
struct PositionRecord<'a> {
    name: &'a str,
    p: [f32; 3],
    v: [f32; 3],
    firmware_ms: u32,
    received_s: f64,
}

/// A `/law/tick` record.
#[derive(Debug, Serialize)]
struct TickRecord<'a> {
    t: f64,
    drones: &'a [TickDrone<'a>],
    obstacles: &'a [TickObstacle<'a>],
    separation: TickSeparation<'a>,
}

/// One drone in a `/law/tick` record.
#[derive(Debug, Serialize)]
struct TickDrone<'a> {
    name: &'a str,
    status: &'static str,
    p: [f64; 3],
    v: [f64; 3],
    u: [f64; 3],
    /// The law's command.
    u_law: [f64; 3],
    /// The separation filter's command (before the output stage's limits).
    u_filter: [f64; 3],
    u_c: [f64; 3],
    u_f: [f64; 3],
    gamma: f64,
    /// What went on the air this tick (none while landing or lost, or when the send failed).
    setpoint: Option<output::Setpoint>,
}

/// The separation filter at one tick, in a `/law/tick` record.
#[derive(Debug, Serialize)]
struct TickSeparation<'a> {
    status: FilterStatus,
    largest_change: f64,
    slack: f64,
    /// The pairs whose constraint binds, by name.
    active: Vec<[&'a str; 2]>,
}

/// One obstacle in a `/law/tick` record.
#[derive(Debug, Serialize)]
struct TickObstacle<'a> {
    name: &'a str,
    p: [f64; 3],
    v: [f64; 3],
}

/// What the operator asks for (Ctrl-C once: land; twice: emergency stop).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Operator {
    /// Fly the mission.
    #[default]
    Fly,
    /// Land everyone now.
    Land,
    /// Emergency stop: motors off everywhere.
    EmergencyStop,
}

/// Where the flight is, for a status line or a test.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Progress {
    /// The phase.
    pub phase: Phase,
    /// Law-phase time, s.
    pub law_time: f64,
    /// Crazyflies connected.
    pub connected: usize,
    /// Smallest pair distance so far, m (infinite before the law phase).
    pub min_distance: f64,
    /// Lowest battery voltage now, V (NaN before the first reading).
    pub lowest_battery: f64,
}

/// Phases of a flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Phase {
    /// Connecting and checking.
    #[default]
    Preflight,
    /// Taking off.
    Takeoff,
    /// The law phase.
    Law,
    /// Landing.
    Landing,
    /// Landed.
    Done,
}

/// Law ticks between two `/scene` records (10 Hz at the paper's 100 Hz).
const SCENE_EVERY: u64 = 10;

struct KeepAlive(tokio::task::JoinHandle<()>);

impl Drop for KeepAlive {
    fn drop(&mut self) {
        self.0.abort();
    }
}

fn operator(opts: &FlightOptions) -> Operator {
    opts.operator
        .as_ref()
        .map_or(Operator::Fly, |o| *o.borrow())
}

fn report(
    opts: &FlightOptions,
    phase: Phase,
    law_time: f64,
    summary: &FlightSummary,
    health: &Health,
) {
    if let Some(p) = &opts.progress {
        let lowest = (0..summary.connected)
            .filter_map(|k| health.get(k).map(|h| h.0))
            .fold(f64::NAN, f64::min);
        let _ = p.send(Progress {
            phase,
            law_time,
            connected: summary.connected,
            min_distance: summary.metrics.min_pair_distance_m,
            lowest_battery: lowest,
        });
    }
}

/// Sleeps `d`, or less if the operator asks for something more urgent than `current`.
async fn wait_or_operator(opts: &FlightOptions, d: Duration, current: Operator) -> Operator {
    let Some(rx) = &opts.operator else {
        sleep(d).await;
        return current;
    };
    let mut rx = rx.clone();
    let deadline = Instant::now() + d;
    let urgency = |o: Operator| match o {
        Operator::Fly => 0,
        Operator::Land => 1,
        Operator::EmergencyStop => 2,
    };
    loop {
        let now = *rx.borrow();
        if urgency(now) > urgency(current) {
            return now;
        }
        tokio::select! {
            _ = tokio::time::sleep_until(deadline) => return current,
            changed = rx.changed() => if changed.is_err() {
                // Nobody can ask any more: just wait.
                tokio::time::sleep_until(deadline).await;
                return current;
            },
        }
    }
}

/// Hands the drone back to the high-level commander and lands it where it is.
async fn land(f: &Flyer, mission: &Mission) -> Result<(), crazyflie_lib::Error> {
    // The land first, then the hand-back: the firmware's planner then has the landing plan
    // when the low-level setpoints' priority drops, so no tick flies its idle "motors off"
    // output (notify-stop first would leave one 10 ms tick of zero thrust).
    f.cf.high_level_commander
        .land(
            f.spec.initial_position.z as f32,
            None,
            mission.land.duration as f32,
            None,
        )
        .await?;
    if f.spec.agent {
        f.cf.commander.notify_setpoint_stop(0).await?;
    }
    Ok(())
}

/// Sends one setpoint.
async fn send(
    f: &Flyer,
    setpoint: &output::Setpoint,
    first: bool,
) -> Result<(), crazyflie_lib::Error> {
    match *setpoint {
        output::Setpoint::FullState { p, v, a } => {
            f.cf.commander
                .setpoint_full_state(p, v, a, [0.0, 0.0, 0.0, 1.0], [0.0; 3])
                .await
        }
        output::Setpoint::VelocityWorld { v } => {
            f.cf.commander
                .setpoint_velocity_world(v[0], v[1], v[2], 0.0)
                .await
        }
        output::Setpoint::Rpyt {
            roll,
            pitch,
            thrust,
        } => {
            if first {
                // The RPYT thrust lock opens with a zero-thrust packet.
                f.cf.commander.setpoint_rpyt(0.0, 0.0, 0.0, 0).await?;
            }
            f.cf.commander.setpoint_rpyt(roll, pitch, 0.0, thrust).await
        }
    }
}

/// Packets per second a Crazyflie needs on its radio: setpoints at the law rate (agents),
/// the 100 Hz estimate log, the 10 Hz health log.
fn packets_per_second(agent: bool, rate_hz: f64) -> f64 {
    (if agent { rate_hz } else { 0.0 }) + 100.0 + 10.0
}

/// The radio budget check: the Crazyflies sharing a radio must fit its packets per second.
pub fn radio_budget(mission: &Mission, opts: &FlightOptions) -> Result<(), FlightError> {
    let mut radios: std::collections::BTreeMap<String, (usize, f64)> = Default::default();
    for cf in mission.crazyflies() {
        let radio = match &cf.uri {
            crate::uri::LinkUri::Radio(a) => format!("radio://{}", a.dongle),
            crate::uri::LinkUri::Sim(a) => format!("sim://{}", a.dongle),
            // A UDP endpoint is its own link.
            crate::uri::LinkUri::Udp { host, port } => format!("udp://{host}:{port}"),
        };
        let e = radios.entry(radio).or_default();
        e.0 += 1;
        e.1 += packets_per_second(cf.agent, mission.rate_hz);
    }
    for (radio, (drones, needed)) in radios {
        if needed > opts.radio_budget {
            return Err(FlightError::RadioBudget {
                radio,
                drones,
                needed,
                budget: opts.radio_budget,
            });
        }
    }
    Ok(())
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

/// Flies `mission` over `transport`.
pub async fn fly(
    mission: &Mission,
    transport: Arc<Transport>,
    opts: &FlightOptions,
) -> Result<FlightSummary, FlightError> {
    radio_budget(mission, opts)?;
    let (flyers, missing) = connect_all(mission, &transport, opts).await?;
    let airborne = Airborne::new(flyers.len());
    let flight = fly_connected(mission, &flyers, &missing, opts, &airborne);
    let result = guarded(&airborne, flight, |up| {
        land_after_failure(&flyers, up, mission)
    })
    .await;
    drain(&flyers).await;
    for f in &flyers {
        f.cf.disconnect().await;
    }
    result.map_err(|failure| match failure {
        Failure::Error(e) => e,
        Failure::Panic(detail) => FlightError::Panic { detail },
    })
}

/// The flyers whose link has died since the last call (marked in `dead`), with the reason.
async fn dead_links(flyers: &[Flyer], dead: &mut [bool]) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (k, f) in flyers.iter().enumerate() {
        if dead[k] {
            continue;
        }
        if let ConnectionStatus::Disconnected(reason) = f.link.status().await {
            dead[k] = true;
            out.push((k, reason));
        }
    }
    out
}

/// After a failure in the air: the drones `up` are landed where they are, and the landing is
/// waited out (with the emergency-stop watchdog's keepalive, when the mission runs it: its
/// silence would stop them in the air).
async fn land_after_failure(flyers: &[Flyer], up: Vec<usize>, mission: &Mission) {
    warn!("the flight failed with drones in the air: landing them");
    for f in up.iter().filter_map(|&k| flyers.get(k)) {
        if let Err(e) = land(f, mission).await {
            warn!(drone = %f.spec.name, "cannot land: {e}");
        }
    }
    let end = Instant::now() + Duration::from_secs_f64(mission.land.duration + 0.5);
    while Instant::now() < end {
        if mission.safety.estop_keepalive {
            for f in flyers {
                let _ = f.cf.supervisor.send_emergency_stop_watchdog().await;
            }
        }
        sleep(Duration::from_millis(250).min(end - Instant::now())).await;
    }
}

/// Waits until every link has carried what was sent before (a land, an emergency stop): a
/// ping goes behind them in the same queue, and its echo means they were acknowledged.
/// crazyflie-lib's `disconnect` drops what is still queued.
async fn drain(flyers: &[Flyer]) {
    futures::future::join_all(flyers.iter().map(|f| async move {
        if let Err(e) = f.cf.link_service.ping().await {
            warn!(drone = %f.spec.name, "no answer before disconnecting: {e}");
        }
    }))
    .await;
}

async fn fly_connected(
    mission: &Mission,
    flyers: &[Flyer],
    missing: &[(MissionCrazyflie, FlightError)],
    opts: &FlightOptions,
    airborne: &Airborne,
) -> Result<FlightSummary, FlightError> {
    let law = &mission.law;
    let n = law.drones();
    let names = mission.object_names();
    let mut summary = FlightSummary {
        mission: mission.name.clone(),
        output: format!("{:?}", opts.output),
        connected: flyers.len(),
        metrics: FlightMetrics::new(law, &names[..n]),
        ticks: 0,
        lowest_battery_v: f64::INFINITY,
        saturated_commands: 0,
        safety_events: Vec::new(),
        final_state: BTreeMap::new(),
        outcome: FlightOutcome::Completed,
        separation: SeparationSummary::new(&mission.separation),
    };

    let t0 = Instant::now();
    record(
        opts,
        t0,
        "/mission",
        &serde_json::json!({"name": mission.name, "file": mission.path.display().to_string(), "text": mission.text}),
    );
    for (spec, e) in missing {
        summary.safety_events.push(SafetyEvent::new(
            None,
            Some(&spec.name),
            EventKind::NotConnected,
            format!("not connected ({e}): flying without it, an obstacle where it stands"),
        ));
    }
    let missing_agent = |i: usize| missing.iter().any(|(s, _)| s.object == i);
    if !(0..n).any(|i| law.delta()[i] > 0.0 && !missing_agent(i)) {
        return Err(FlightError::Connect {
            name: missing
                .first()
                .map_or_else(String::new, |(s, _)| s.name.clone()),
            detail: "cannot fly without it: no connected drone knows the reference".into(),
        });
    }

    // Firmware parameters: the controller the output mode needs, the estimator, the
    // mission's own, and a Kalman reset at the mission's initial position.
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
    let estimate_drones: Vec<_> = flyers
        .iter()
        .map(|f| (f.spec.object, f.spec.name.clone(), f.cf.clone()))
        .collect();
    // crazyflie-lib's log set-up has no timeout of its own.
    let setup_timeout = |what: &str| FlightError::Connect {
        name: "every Crazyflie".into(),
        detail: format!(
            "{what} not set up within {:.1} s",
            opts.connect_timeout.as_secs_f64()
        ),
    };
    let source = timeout(
        opts.connect_timeout,
        OnboardEstimate::start(&estimate_drones, names.len(), 10, opts.recorder.is_some()),
    )
    .await
    .map_err(|_| setup_timeout("the position log"))??;
    let health = timeout(opts.connect_timeout, Health::start(flyers))
        .await
        .map_err(|_| setup_timeout("the health log"))??;
    preflight(flyers, &health, &source, mission.safety.geofence, opts).await?;
    info!("pre-flight checks passed");

    // Nothing takes off once the operator has asked to stop.
    if operator(opts) != Operator::Fly {
        summary.safety_events.push(SafetyEvent::new(
            None,
            None,
            EventKind::OperatorLand,
            "the operator stopped the run before take-off: nothing took off",
        ));
        finish(&mut summary, mission, flyers, missing, |_| {
            FinalState::NotFlown
        });
        return Ok(summary);
    }

    // Take-off.
    let keepalive = mission.safety.estop_keepalive.then(|| {
        let cfs: Vec<Arc<Crazyflie>> = flyers.iter().map(|f| f.cf.clone()).collect();
        KeepAlive(tokio::spawn(async move {
            loop {
                for cf in &cfs {
                    let _ = cf.supervisor.send_emergency_stop_watchdog().await;
                }
                sleep(Duration::from_millis(250)).await;
            }
        }))
    });
    record(opts, t0, "/phase", &serde_json::json!({"phase": "Takeoff"}));
    report(opts, Phase::Takeoff, 0.0, &summary, &health);
    for (k, f) in flyers.iter().enumerate().filter(|(_, f)| f.spec.flown) {
        let z = f.spec.initial_position.z + mission.takeoff.height;
        // Up from now on for the guard, even if the send fails: it may have gone out.
        airborne.took_off(k);
        f.cf.high_level_commander
            .take_off(z as f32, None, mission.takeoff.duration as f32, None)
            .await
            .map_err(link_err(f))?;
    }
    let mut order = wait_or_operator(
        opts,
        Duration::from_secs_f64(mission.takeoff.duration + 0.5),
        Operator::Fly,
    )
    .await;
    info!("take-off done; law phase");

    // The law phase.
    let dt = 1.0 / mission.rate_hz;
    let duration = law.reference().duration();
    let ticks = (duration * mission.rate_hz).round() as u64;
    let agents: Vec<Option<&Flyer>> = (0..n)
        .map(|i| flyers.iter().find(|f| f.spec.object == i))
        .collect();
    let fixed: Vec<Option<Vector3<f64>>> = mission
        .obstacles
        .iter()
        .map(|o| match &o.kind {
            crate::mission::ObstacleKind::Fixed { position } => Some(*position),
            _ => None,
        })
        .collect();
    let safety = mission.safety;
    // A missing agent stays where it stands: out of the formation, an obstacle.
    let mut status: Vec<Status> = agents
        .iter()
        .map(|a| {
            if a.is_some() {
                Status::Flying
            } else {
                Status::Lost
            }
        })
        .collect();
    let mut states: Vec<DroneState> = mission
        .drones
        .iter()
        .map(|d| DroneState {
            p: d.initial_position,
            v: Vector3::zeros(),
        })
        .collect();
    let mut last_u = vec![Vector3::zeros(); n];
    let mut sent_setpoints: Vec<Option<output::Setpoint>> = vec![None; n];
    let mut refs: Vec<Option<ReferenceState>> = vec![None; n];
    let mut obstacles: Vec<Vector3<f64>> = mission
        .obstacles
        .iter()
        .map(|o| o.initial_position())
        .collect();
    let mut obstacle_v = vec![Vector3::zeros(); obstacles.len()];
    let (mut ws, mut cmds) = (Workspace::new(), Vec::<Command>::with_capacity(n));
    let mut stage = Stage::new(mission.separation, mission.safety.geofence);
    // Missed ticks are skipped, never burst: after a stall the loop goes on at the tick the
    // clock is at, instead of running the missed ones back to back on stale samples.
    let law_start = Instant::now();
    let mut clock = tokio::time::interval_at(law_start, Duration::from_secs_f64(dt));
    clock.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let latest = |k: usize| -> Option<Sample> { source.latest(k) };
    let mut tick = 0;
    let mut link_dead = vec![false; flyers.len()];
    let rules = Rules::new(mission.safety);
    let mut recorded_events = 0;
    let mut samples = Vec::new();
    while order == Operator::Fly && tick <= ticks {
        clock.tick().await;
        let due = (law_start.elapsed().as_secs_f64() / dt).round() as u64;
        if due > tick {
            warn!("law ticks {tick} to {} missed: skipped", due - 1);
            tick = due;
            if tick > ticks {
                break;
            }
        }
        let busy = std::time::Instant::now();
        order = operator(opts);
        let t = tick as f64 * dt;
        report(opts, Phase::Law, t, &summary, &health);
        let now = Instant::now();
        let mut land_all = None;
        // A link that died (no acknowledgement within crazyflie-link's timeout), whatever
        // the drone is doing: an agent is out, an obstacle where it was; an obstacle drone's
        // loss is said too.
        for (k, reason) in dead_links(flyers, &mut link_dead).await {
            let f = &flyers[k];
            let agent = f.spec.agent.then(|| &mut status[f.spec.object]);
            rules
                .link_lost(t, &f.spec.name, agent, &reason)
                .apply(&mut summary.safety_events, &mut land_all);
        }
        sent_setpoints.iter_mut().for_each(|s| *s = None);
        for (i, s) in states.iter_mut().enumerate() {
            let Some(sample) = latest(i) else { continue };
            let age = now.saturating_duration_since(sample.received).as_secs_f64();
            // The sample is a few ms old: carry it to now under the last command.
            let r = ReferenceState {
                p: sample.p,
                v: sample.v,
            }
            .ahead(&last_u[i], age.min(safety.max_sample_age));
            *s = DroneState { p: r.p, v: r.v };
            rules
                .sample(t, &names[i], &mut status[i], age, &s.p)
                .apply(&mut summary.safety_events, &mut land_all);
        }
        for (j, o) in obstacles.iter_mut().enumerate() {
            if let Some(p) = fixed[j] {
                *o = p;
            } else if let Some(sample) = latest(n + j) {
                *o = sample.p;
                obstacle_v[j] = sample.v;
            }
        }
        let active: Vec<bool> = status.iter().map(|s| *s == Status::Flying).collect();
        // Who flew the law at this tick, as the recording keeps it (a failed send below
        // changes `status` for the next tick, not for this one).
        let law_status: Vec<&'static str> = status.iter().map(|s| s.name()).collect();
        law.inputs_active(
            &Snapshot {
                t,
                drones: &states,
                obstacles: &obstacles,
            },
            &active,
            &mut ws,
            &mut cmds,
        )?;
        // The separation filter between the law and the output stage.
        let filtered = stage.run(law, t, &states, &active, &cmds, &obstacles, &obstacle_v);
        summary.separation.observe(filtered);
        summary
            .metrics
            .observe(law, t, &states, &obstacles, &active);
        if tick % 10 == 0 {
            for k in 0..flyers.len() {
                if let Some((vbat, _, _)) = health.get(k) {
                    summary.lowest_battery_v = summary.lowest_battery_v.min(vbat);
                }
            }
        }
        // Setpoints to the drones in the formation; a drone that leaves it is landed once
        // (crazyflie-link resends a packet until it is acknowledged; a land sent again after
        // touchdown would plan a new landing from the floor, motors turning).
        for (i, f) in agents.iter().enumerate() {
            let Some(f) = f else { continue };
            let sent = match status[i] {
                Status::Lost => continue,
                Status::Landing { sent: true } => continue,
                Status::Landing { sent: false } => {
                    status[i] = Status::Landing { sent: true };
                    let sent = land(f, mission).await;
                    if sent.is_ok()
                        && let Some(k) = flyers.iter().position(|g| g.spec.object == i)
                    {
                        airborne.landed(k);
                    }
                    sent
                }
                Status::Flying => {
                    let (u, clipped) = opts.limits.apply(&filtered.u[i]);
                    if clipped {
                        summary.saturated_commands += 1;
                    }
                    last_u[i] = u;
                    let r = if opts.output == OutputMode::FullState {
                        // A reference integrated from u, pulled towards the measured state so
                        // that it cannot run away from a drone that lags (and filters noise).
                        let r = refs[i].get_or_insert(ReferenceState {
                            p: states[i].p,
                            v: states[i].v,
                        });
                        let (kh, kz) = (
                            (dt / opts.reference_tau.0).min(1.0),
                            (dt / opts.reference_tau.1).min(1.0),
                        );
                        let k = Vector3::new(kh, kh, kz);
                        r.p += (states[i].p - r.p).component_mul(&k);
                        r.v += (states[i].v - r.v).component_mul(&k);
                        let now_ref = *r;
                        r.advance(&u, dt);
                        Some(now_ref)
                    } else {
                        None
                    };
                    let sp = output::setpoint(
                        opts.output,
                        &u,
                        &states[i].p,
                        &states[i].v,
                        r,
                        opts.velocity_gain,
                        &opts.thrust,
                    );
                    sent_setpoints[i] = Some(sp);
                    send(f, &sp, tick == 0).await
                }
            };
            if let Err(e) = sent {
                sent_setpoints[i] = None;
                if let Some(k) = flyers.iter().position(|g| g.spec.object == i) {
                    link_dead[k] = true;
                }
                rules
                    .link_lost(t, &names[i], Some(&mut status[i]), &e.to_string())
                    .apply(&mut summary.safety_events, &mut land_all);
            }
        }
        if let Some(why) = land_all {
            summary.safety_events.push(rules.land_all(t, why));
            order = Operator::Land;
        }
        summary.ticks += 1;
        tick += 1;
        if opts.recorder.is_some() {
            if tick == 1 {
                record(opts, t0, "/phase", &serde_json::json!({"phase": "Law"}));
            }
            record_positions(opts, t0, &source, &names, &mut samples);
            let v3 = |v: &Vector3<f64>| [v.x, v.y, v.z];
            let drones: Vec<TickDrone> = (0..n)
                .map(|i| TickDrone {
                    name: &names[i],
                    status: law_status[i],
                    p: v3(&states[i].p),
                    v: v3(&states[i].v),
                    u: v3(&last_u[i]),
                    u_law: v3(&cmds[i].u),
                    u_filter: v3(&filtered.u[i]),
                    u_c: v3(&cmds[i].u_c),
                    u_f: v3(&cmds[i].u_f),
                    gamma: cmds[i].gamma,
                    setpoint: sent_setpoints[i],
                })
                .collect();
            let obs: Vec<TickObstacle> = obstacles
                .iter()
                .enumerate()
                .map(|(j, p)| TickObstacle {
                    name: &names[n + j],
                    p: v3(p),
                    v: v3(&obstacle_v[j]),
                })
                .collect();
            let separation = TickSeparation {
                status: filtered.status,
                largest_change: filtered.largest_change,
                slack: filtered.slack,
                active: filtered
                    .active
                    .iter()
                    .map(|[a, b]| [names[*a].as_str(), names[*b].as_str()])
                    .collect(),
            };
            record(
                opts,
                t0,
                "/law/tick",
                &TickRecord {
                    t,
                    drones: &drones,
                    obstacles: &obs,
                    separation,
                },
            );
            if (tick - 1) % SCENE_EVERY == 0 {
                let zones = |i: usize, j: usize| {
                    let z = law.zones().get(i, j);
                    (z.d_r, z.d_c)
                };
                let agents: Vec<SceneObject> = (0..n)
                    .map(|i| SceneObject {
                        name: &names[i],
                        p: states[i].p,
                        zones: zones(i, i),
                        spot: Some(law.spot(i, t)),
                        status: law_status[i],
                    })
                    .collect();
                let obs: Vec<SceneObject> = obstacles
                    .iter()
                    .enumerate()
                    .map(|(j, p)| SceneObject {
                        name: &names[n + j],
                        p: *p,
                        zones: zones(0, n + j),
                        spot: None,
                        status: "obstacle",
                    })
                    .collect();
                let ns = Instant::now().saturating_duration_since(t0).as_nanos() as u64;
                record_at(opts, ns, SCENE_TOPIC, &foxglove::scene(ns, &agents, &obs));
            }
            record_safety(opts, t0, &summary, &mut recorded_events);
            if (tick - 1) % 10 == 0 {
                let h: Vec<_> = flyers
                    .iter()
                    .enumerate()
                    .filter_map(|(k, f)| {
                        health.get(k).map(|(vbat, info, var)| {
                            serde_json::json!({"name": f.spec.name, "vbat": vbat, "supervisor_info": info, "supervisor": super::supervisor::flags(info), "variance": var})
                        })
                    })
                    .collect();
                record(
                    opts,
                    t0,
                    "/health",
                    &serde_json::json!({"t": t, "crazyflies": h}),
                );
                let mut links = Vec::with_capacity(flyers.len());
                for f in flyers {
                    if let Some(s) = f.link.link_statistics().await {
                        links.push(serde_json::json!({
                            "name": f.spec.name,
                            "link_quality": s.link_quality,
                            "uplink_rate": s.uplink_rate,
                            "downlink_rate": s.downlink_rate,
                            "radio_send_rate": s.radio_send_rate,
                            "avg_retries": s.avg_retries,
                            "power_detector_rate": s.power_detector_rate,
                            "rssi_dbm": s.rssi,
                        }));
                    }
                }
                if !links.is_empty() {
                    record(
                        opts,
                        t0,
                        "/link",
                        &serde_json::json!({"t": t, "crazyflies": links}),
                    );
                }
            }
        }
        if let Some(times) = &opts.tick_times
            && let Ok(mut v) = times.lock()
        {
            v.push(busy.elapsed().as_secs_f64() * 1e6);
        }
    }
    let t_end = Some(tick as f64 * dt);
    if operator(opts) == Operator::Land {
        summary.safety_events.push(SafetyEvent::new(
            t_end,
            None,
            EventKind::OperatorLand,
            "the operator asked every drone to land",
        ));
    }
    if order == Operator::Land && tick <= ticks {
        summary.safety_events.push(SafetyEvent::new(
            t_end,
            None,
            EventKind::EarlyLanding,
            "landing before the end of the law phase",
        ));
    }

    if order == Operator::EmergencyStop {
        summary.safety_events.push(SafetyEvent::new(
            t_end,
            None,
            EventKind::EmergencyStop,
            "emergency stop sent to every drone",
        ));
        for _ in 0..3 {
            for f in flyers {
                let _ = f.cf.supervisor.send_emergency_stop().await;
            }
            sleep(Duration::from_millis(20)).await;
        }
        drop(keepalive);
        record_positions(opts, t0, &source, &names, &mut samples);
        record_safety(opts, t0, &summary, &mut recorded_events);
        record(
            opts,
            t0,
            "/phase",
            &serde_json::json!({"phase": "EmergencyStop"}),
        );
        finish(&mut summary, mission, flyers, missing, |_| {
            FinalState::Locked
        });
        airborne.clear();
        return Ok(summary);
    }

    // Landing: the high-level commander takes over again at once.
    info!("landing");
    record_safety(opts, t0, &summary, &mut recorded_events);
    record(opts, t0, "/phase", &serde_json::json!({"phase": "Landing"}));
    report(opts, Phase::Landing, duration, &summary, &health);
    for (k, f) in flyers.iter().enumerate().filter(|(_, f)| f.spec.flown) {
        let state = f.spec.agent.then(|| status[f.spec.object]);
        if state == Some(Status::Landing { sent: true }) {
            // Landed already, once.
            continue;
        }
        // (An agent is Lost only when its link died.)
        if link_dead[k] {
            continue;
        }
        if land(f, mission).await.is_ok() {
            airborne.landed(k);
        } else {
            link_dead[k] = true;
            summary.safety_events.push(SafetyEvent::new(
                t_end,
                Some(&flyers[k].spec.name),
                EventKind::LinkLost,
                "link lost while landing",
            ));
        }
    }
    if wait_or_operator(
        opts,
        Duration::from_secs_f64(mission.land.duration + 0.5),
        Operator::Land,
    )
    .await
        == Operator::EmergencyStop
    {
        for f in flyers {
            let _ = f.cf.supervisor.send_emergency_stop().await;
        }
        summary.safety_events.push(SafetyEvent::new(
            t_end,
            None,
            EventKind::EmergencyStop,
            "emergency stop sent to every drone while landing",
        ));
    }
    drop(keepalive);
    airborne.clear();
    record_positions(opts, t0, &source, &names, &mut samples);
    record_safety(opts, t0, &summary, &mut recorded_events);
    record(opts, t0, "/phase", &serde_json::json!({"phase": "Done"}));
    report(opts, Phase::Done, duration, &summary, &health);
    for k in 0..flyers.len() {
        if let Some((vbat, _, _)) = health.get(k) {
            summary.lowest_battery_v = summary.lowest_battery_v.min(vbat);
        }
    }
    let stopped = summary
        .safety_events
        .iter()
        .any(|e| e.kind == EventKind::EmergencyStop);
    finish(&mut summary, mission, flyers, missing, |k| {
        let f = &flyers[k];
        if stopped {
            FinalState::Locked
        } else if link_dead[k] {
            FinalState::Lost
        } else {
            // Down when its position, fresh (under a second old), is within 10 cm of its
            // start height.
            let now = Instant::now();
            match source.latest(f.spec.object) {
                Some(s)
                    if s.p.z <= f.spec.initial_position.z + 0.1
                        && now.saturating_duration_since(s.received) < Duration::from_secs(1) =>
                {
                    FinalState::Landed
                }
                _ => FinalState::Airborne,
            }
        }
    });
    Ok(summary)
}

/// Fills the summary's final states (`flown(k)`: the state of flyer k, for the flown ones)
/// and its outcome.
fn finish(
    summary: &mut FlightSummary,
    mission: &Mission,
    flyers: &[Flyer],
    missing: &[(MissionCrazyflie, FlightError)],
    flown: impl Fn(usize) -> FinalState,
) {
    let names = mission.object_names();
    for name in &names {
        let state = match flyers.iter().position(|f| &f.spec.name == name) {
            Some(k) if flyers[k].spec.flown => flown(k),
            _ => FinalState::NotFlown,
        };
        summary.final_state.insert(name.clone(), state);
    }
    debug_assert!(
        missing
            .iter()
            .all(|(s, _)| summary.final_state[&s.name] == FinalState::NotFlown)
    );
    summary.outcome = FlightOutcome::of(&summary.safety_events, &summary.final_state);
}
