//! Flying a mission, as short steps: connect every Crazyflie in parallel
//! ([`super::connect`]), apply the firmware parameters, start the position and health logs,
//! pass the pre-flight checks ([`super::health`]), then one loop at the law's rate from
//! take-off to the end: each tick the drones' observations go into the flight's state
//! machine ([`super::machine`]), its plan is carried out ([`super::effects`]), a law tick
//! runs the law, the separation filter and the output stage ([`super::steer`]), and
//! everything is recorded ([`super::records`]). From take-off on, a guard
//! ([`super::guard`]) lands every drone in the air on any failure. The clock is tokio's:
//! real for flights, paused (virtual) for fast dry runs.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;
use tokio::time::{Instant, MissedTickBehavior, timeout};
use tracing::{info, warn};

use super::connect::{Flyer, Params, apply_params, connect_all};
use super::effects::{
    Broadcaster, Every250ms, Unsent, carry_out, dead_links, drain, keepalive, land_after_failure,
    pinger, send_setpoints,
};
use super::events::{EventKind, FinalState, FlightOutcome, SafetyEvent};
use super::guard::{Airborne, Failure, guarded};
use super::health::{Health, disarm, preflight};
use super::log_watch::Trouble;
use super::machine::{Action, Craft, LawTick, Machine, Observed, Seen, Timing};
pub use super::machine::{Operator, Phase};
use super::output::{AccelLimits, OutputMode, ThrustMap};
use super::position::{ESTIMATE_PERIOD_MS, OnboardEstimate, PositionError, PositionSource, Sample};
use super::reconnect::Reconnector;
use super::records::FlightRecord;
use super::round_trip;
use super::steer::{OutputStage, Steer};
use super::toc_cache::TocStore;
use super::transport::{Transport, TransportError};
use crate::law::LawError;
use crate::metrics::FlightMetrics;
use crate::mission::{Crazyflie as MissionCrazyflie, Mission};
use crate::separation::SeparationSummary;

pub use super::connect::connect_only;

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
    /// A fault on demand: the loop blocked once, at a law time, for a while
    /// (`--fault station-stall=T+D`).
    pub station_stall: Option<crate::fault::StationStall>,
}

impl Default for FlightOptions {
    fn default() -> Self {
        FlightOptions {
            output: OutputMode::FullState,
            connect_timeout: Duration::from_secs(10),
            toc_cache: None,
            min_battery: 3.7,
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
            station_stall: None,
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
    /// A pre-flight check failed.
    #[error("{name}: pre-flight check `{check}` failed: {detail}")]
    Preflight {
        /// The drone.
        name: String,
        /// The check.
        check: super::health::PreflightCheck,
        /// By how much.
        detail: String,
    },
    /// The positioning system could not start.
    #[error(transparent)]
    Position(#[from] PositionError),
    /// The law refused a snapshot.
    #[error(transparent)]
    Law(#[from] LawError),
    /// The flight panicked (a bug).
    #[error("the flight stopped on a bug ({detail})")]
    Panic {
        /// The panic's message.
        detail: String,
    },
    /// The flight failed with drones in the air: they were sent a land, and their landing
    /// waited out, before this was returned.
    #[error("{source}: the flight failed in the air; sent a land: {}", landed.join(", "))]
    InAir {
        /// What failed.
        source: Box<FlightError>,
        /// The drones that were up, sent a land.
        landed: Vec<String>,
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

/// Flies `mission` over `transport`.
pub async fn fly(
    mission: &Mission,
    transport: Arc<Transport>,
    opts: &FlightOptions,
) -> Result<FlightSummary, FlightError> {
    let tocs = TocStore::new(opts.toc_cache.as_deref());
    let (flyers, missing) = connect_all(mission, &transport, opts, &tocs).await?;
    let airborne = Airborne::new(flyers.len());
    // The transport lives until the links are closed: in `sim` it holds the simulated world.
    let again = (transport.clone(), tocs);
    let flight = fly_connected(mission, &flyers, &missing, opts, &airborne, again);
    let result = guarded(&airborne, flight, |up| {
        land_after_failure(&flyers, up, mission)
    })
    .await;
    drain(&flyers).await;
    for f in &flyers {
        f.cf().disconnect().await;
    }
    result.map_err(|(failure, up)| {
        let e = match failure {
            Failure::Error(e) => e,
            Failure::Panic(detail) => FlightError::Panic { detail },
        };
        if up.is_empty() {
            return e;
        }
        FlightError::InAir {
            source: Box::new(e),
            landed: up.iter().map(|&k| flyers[k].spec.name.clone()).collect(),
        }
    })
}

async fn fly_connected(
    mission: &Mission,
    flyers: &[Flyer],
    missing: &[(MissionCrazyflie, FlightError)],
    opts: &FlightOptions,
    airborne: &Airborne,
    (transport, tocs): (Arc<Transport>, TocStore),
) -> Result<FlightSummary, FlightError> {
    let record = FlightRecord::new(opts.recorder.clone());
    record.write(
        "/mission",
        &serde_json::json!({
            "name": mission.name,
            "file": mission.path.display().to_string(),
            "text": mission.text,
            "filter_revision": crate::separation::REVISION,
        }),
    );
    let mut summary = FlightSummary::new(mission, opts, flyers.len());
    note_missing(mission, missing, &mut summary)?;
    apply_params(flyers, mission, opts).await?;
    let (source, health) = start_logs(flyers, mission, opts).await?;
    // Set up before anything is armed: a failure here leaves nothing to undo.
    let broadcast = transport
        .broadcast(flyers.iter().map(|f| &f.spec.uri))
        .await?;
    let armed = preflight(flyers, &health, &source, mission.safety.geofence, opts).await?;
    info!("pre-flight checks passed");
    let lead = round_trip::leads(flyers, mission.object_names().len()).await;
    let cx = Context {
        mission,
        flyers,
        opts,
        source: &source,
        health: &health,
        airborne,
        lead: &lead,
    };
    let logs = (source.clone(), health.clone());
    let again = Reconnector::new(transport, tocs, logs, Params::of(mission, opts));
    let mut flight = Flight::new(cx, record, again, Broadcaster::start(broadcast));
    flight.run(&mut summary).await?;
    if !flight.machine.took_off() {
        disarm(flyers, &armed).await;
    }
    finish(
        &mut summary,
        mission,
        flyers,
        &flight.machine.final_states(),
    );
    Ok(summary)
}

impl FlightSummary {
    fn new(mission: &Mission, opts: &FlightOptions, connected: usize) -> FlightSummary {
        let names = mission.object_names();
        FlightSummary {
            mission: mission.name.clone(),
            output: format!("{:?}", opts.output),
            connected,
            metrics: FlightMetrics::new(&mission.law, &names[..mission.law.drones()]),
            ticks: 0,
            lowest_battery_v: f64::INFINITY,
            saturated_commands: 0,
            safety_events: Vec::new(),
            final_state: BTreeMap::new(),
            outcome: FlightOutcome::Completed,
            separation: SeparationSummary::new(&mission.separation),
        }
    }
}

/// The drones that did not connect, as events; refuses to fly when no connected drone knows
/// the reference.
fn note_missing(
    mission: &Mission,
    missing: &[(MissionCrazyflie, FlightError)],
    summary: &mut FlightSummary,
) -> Result<(), FlightError> {
    for (spec, e) in missing {
        summary.safety_events.push(SafetyEvent::new(
            None,
            Some(&spec.name),
            EventKind::NotConnected,
            format!("not connected ({e}): flying without it, an obstacle where it stands"),
        ));
    }
    let law = &mission.law;
    let here = |i: usize| !missing.iter().any(|(s, _)| s.object == i);
    if (0..law.drones()).any(|i| law.delta()[i] > 0.0 && here(i)) {
        return Ok(());
    }
    Err(FlightError::Connect {
        name: missing
            .first()
            .map_or_else(String::new, |(s, _)| s.name.clone()),
        detail: "cannot fly without it: no connected drone knows the reference".into(),
    })
}

/// The position log (every drone's estimate at 100 Hz) and the health log (10 Hz), each set
/// up within the connect timeout (crazyflie-lib's log set-up has no timeout of its own).
async fn start_logs(
    flyers: &[Flyer],
    mission: &Mission,
    opts: &FlightOptions,
) -> Result<(OnboardEstimate, Health), FlightError> {
    let setup_timeout = |what: &str| FlightError::Connect {
        name: "every Crazyflie".into(),
        detail: format!(
            "{what} not set up within {:.1} s",
            opts.connect_timeout.as_secs_f64()
        ),
    };
    let drones: Vec<_> = flyers
        .iter()
        .map(|f| (f.spec.object, f.spec.name.clone(), f.cf()))
        .collect();
    let objects = mission.object_names().len();
    let keep = opts.recorder.is_some();
    let source = timeout(
        opts.connect_timeout,
        OnboardEstimate::start(&drones, objects, ESTIMATE_PERIOD_MS, keep),
    )
    .await
    .map_err(|_| setup_timeout("the position log"))??;
    let health = timeout(opts.connect_timeout, Health::start(flyers))
        .await
        .map_err(|_| setup_timeout("the health log"))??;
    Ok((source, health))
}

/// How much sooner than the machine's window a reconnection gives up, s: its success then
/// reaches the machine while it still waits.
const RECONNECT_MARGIN_S: f64 = 0.25;

/// A firmware that neither streams nor answers while its radio acknowledges: as good as a
/// dead link.
const UNANSWERED: &str = "its firmware answers nothing: its logs silent, a probe unanswered";

/// A sample's age at `now`, s: from when it was taken (its source's timestamp on the
/// station's clock), not from when it arrived.
fn age(now: Instant, s: &Sample) -> f64 {
    now.saturating_duration_since(s.taken).as_secs_f64()
}

fn operator(opts: &FlightOptions) -> Operator {
    opts.operator
        .as_ref()
        .map_or(Operator::Fly, |o| *o.borrow())
}

/// What the flight works with: the mission, the connected drones, the options, the position
/// source, the health log, and the guard's record of who is up.
#[derive(Clone, Copy)]
struct Context<'a> {
    mission: &'a Mission,
    flyers: &'a [Flyer],
    opts: &'a FlightOptions,
    source: &'a dyn PositionSource,
    health: &'a Health,
    airborne: &'a Airborne,
    /// Each object's link round trip, s (0: not led): how far ahead of its sample the law
    /// takes an agent's state ([`round_trip`]), in full-state mode only.
    lead: &'a [f64],
}

/// The flight from take-off on: the state machine, the law, and their effects.
struct Flight<'a> {
    cx: Context<'a>,
    record: FlightRecord,
    machine: Machine,
    steer: Steer<'a>,
    names: Vec<String>,
    /// The flyer of each agent (None: not connected).
    agents: Vec<Option<usize>>,
    /// Links crazyflie-link has declared dead.
    dead: Vec<bool>,
    /// Sends that failed since the last tick, by flyer.
    failed: Vec<Option<String>>,
    /// Setpoints refused since the last tick, by flyer.
    refused: Vec<Option<String>>,
    /// Agents whose first setpoint went out.
    opened: Vec<bool>,
    /// Every object's newest sample this tick.
    samples: Vec<Option<Sample>>,
    /// Objects whose samples are not taken for now, the last one taken ageing instead.
    distrusted: Vec<Distrust>,
    /// Lost links being connected again.
    again: Reconnector,
    /// Flyers whose link came back since the last tick.
    back: Vec<bool>,
    /// To every drone at once (the emergency stop).
    broadcast: Option<Broadcaster>,
    /// Flyers whose link came back to a restarted firmware since the last tick.
    rebooted: Vec<bool>,
    keepalive: Option<Every250ms>,
    pinger: Option<Every250ms>,
    law_time: f64,
    /// The station stall still to come, if any (`FlightOptions::station_stall`).
    stall: Option<crate::fault::StationStall>,
}

impl<'a> Flight<'a> {
    fn new(
        cx: Context<'a>,
        record: FlightRecord,
        again: Reconnector,
        broadcast: Broadcaster,
    ) -> Flight<'a> {
        let Context {
            mission,
            flyers,
            opts,
            ..
        } = cx;
        let n = mission.law.drones();
        let crafts = flyers
            .iter()
            .map(|f| Craft {
                name: f.spec.name.clone(),
                agent: f.spec.agent.then_some(f.spec.object),
                flown: f.spec.flown,
                start: f.spec.initial_position,
            })
            .collect();
        let timing = Timing::new(
            mission.rate_hz,
            mission.law.reference().duration(),
            mission.takeoff.duration,
            mission.land.duration,
        );
        let out = OutputStage {
            mode: opts.output,
            limits: opts.limits,
            reference_tau: opts.reference_tau,
            velocity_gain: opts.velocity_gain,
            thrust: opts.thrust,
        };
        Flight {
            cx,
            record,
            machine: Machine::new(crafts, n, mission.safety, timing)
                .with_clearance(mission.separation.min_distance),
            steer: Steer::new(mission, out),
            names: mission.object_names(),
            agents: (0..n)
                .map(|i| {
                    flyers
                        .iter()
                        .position(|f| f.spec.agent && f.spec.object == i)
                })
                .collect(),
            dead: vec![false; flyers.len()],
            failed: vec![None; flyers.len()],
            refused: vec![None; flyers.len()],
            opened: vec![false; n],
            samples: vec![None; mission.object_names().len()],
            distrusted: vec![Distrust::No; mission.object_names().len()],
            again,
            back: vec![false; flyers.len()],
            broadcast: Some(broadcast),
            rebooted: vec![false; flyers.len()],
            keepalive: None,
            pinger: None,
            law_time: 0.0,
            stall: opts.station_stall,
        }
    }

    /// Ticks at the law's rate until the machine is done. Missed ticks are skipped, never
    /// burst: after a stall the loop goes on at the tick the clock is at.
    async fn run(&mut self, summary: &mut FlightSummary) -> Result<(), FlightError> {
        let dt = 1.0 / self.cx.mission.rate_hz;
        let start = Instant::now();
        let mut clock = tokio::time::interval_at(start, Duration::from_secs_f64(dt));
        clock.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let mut next = 0;
        while !self.machine.done() {
            self.stall_if_due(next).await;
            // The tick the clock is at: the one it scheduled, or, after a stall (tokio hands
            // back the first missed deadline at once), the last one whose time has come.
            // (Floored: a wake-up less than a tick late is that tick, late.)
            let at = clock.tick().await;
            let scheduled = (at.saturating_duration_since(start).as_secs_f64() / dt).round();
            let now = (start.elapsed().as_secs_f64() / dt).floor();
            let tick = (scheduled.max(now) as u64).max(next);
            if tick > next {
                warn!("ticks {next} to {} missed: skipped", tick - 1);
            }
            next = tick + 1;
            self.tick(tick, summary).await?;
        }
        self.late_returns().await;
        if let Some(b) = self.broadcast.take() {
            b.finish().await;
        }
        self.record.positions(self.cx.source, &self.names);
        self.record.events(&summary.safety_events);
        Ok(())
    }

    /// The station stall of `--fault station-stall`, once its law time has come: the control
    /// loop blocked (a loaded laptop), no tick and no send meanwhile while the drones fly on;
    /// the loop then goes on at the tick the clock is at.
    async fn stall_if_due(&mut self, tick: u64) {
        if let Some(s) = self.stall
            && self.machine.law_time(tick).is_some_and(|t| t >= s.t_s)
        {
            self.stall = None;
            warn!("station stalled for {:.2} s (--fault)", s.d_s);
            let d = Duration::try_from_secs_f64(s.d_s).unwrap_or(Duration::ZERO);
            tokio::time::sleep(d).await;
        }
    }

    /// One station tick: observe, decide, act, record.
    async fn tick(&mut self, tick: u64, summary: &mut FlightSummary) -> Result<(), FlightError> {
        let busy = std::time::Instant::now();
        let seen = self.observe().await;
        let plan = self.machine.step(tick, operator(self.cx.opts), &seen);
        summary.safety_events.extend(plan.events.iter().cloned());
        if let Some(phase) = plan.entered {
            self.entered(phase);
        }
        for &(k, a) in &plan.actions {
            if let Action::Reconnect { ticks } = a {
                // Handed back before the machine gives up waiting, never just after.
                let dt = 1.0 / self.cx.mission.rate_hz;
                let window = (ticks as f64 * dt - RECONNECT_MARGIN_S).max(0.0);
                let window = Duration::from_secs_f64(window);
                self.again.start(k, self.cx.flyers[k].spec.clone(), window);
                // What the new link brings may be a firmware that restarted out of reach:
                // nothing of it counts until its health log says.
                let d = &mut self.distrusted[self.cx.flyers[k].spec.object];
                *d = (*d).max(Distrust::Reconnecting);
                self.cx.health.forget(k);
            }
        }
        let failed = carry_out(
            self.cx.flyers,
            &plan.actions,
            self.cx.mission,
            self.cx.airborne,
        )
        .await;
        if plan
            .actions
            .iter()
            .any(|(_, a)| *a == Action::EmergencyStop)
            && let Some(b) = &self.broadcast
        {
            b.estop();
        }
        for (k, e) in failed {
            self.failed[k].get_or_insert(e);
        }
        if let Some(law) = &plan.law {
            self.law_tick(law, summary).await?;
        }
        self.record.positions(self.cx.source, &self.names);
        self.record.events(&summary.safety_events);
        if tick.is_multiple_of(10) {
            self.health(tick, summary).await;
        }
        self.report(summary);
        if plan.law.is_some()
            && let Some(times) = &self.cx.opts.tick_times
            && let Ok(mut v) = times.lock()
        {
            v.push(busy.elapsed().as_secs_f64() * 1e6);
        }
        Ok(())
    }

    /// What is known of every flyer now: its newest sample and its age, its link (dead, or
    /// a send that failed), its supervisor and battery.
    async fn observe(&mut self) -> Vec<Observed> {
        for b in self.again.back() {
            let k = b.k;
            self.cx.flyers[k].reconnected(b.linked);
            self.dead[k] = false;
            self.failed[k] = None;
            self.back[k] = true;
            self.rebooted[k] = b.rebooted;
        }
        for (k, reason) in dead_links(self.cx.flyers, &mut self.dead).await {
            self.failed[k].get_or_insert(reason);
        }
        let mut restarted = vec![false; self.cx.flyers.len()];
        for (k, f) in self.cx.flyers.iter().enumerate() {
            // Both taken, the graver kept.
            let (a, b) = (
                self.cx.source.trouble(f.spec.object),
                self.cx.health.trouble(k),
            );
            match Trouble::graver(a, b) {
                Some(Trouble::Restarted) => restarted[k] = true,
                Some(Trouble::Unanswered) => {
                    self.failed[k].get_or_insert_with(|| UNANSWERED.to_string());
                }
                None => {}
            }
        }
        for (k, f) in self.cx.flyers.iter().enumerate() {
            let d = &mut self.distrusted[f.spec.object];
            if restarted[k] || self.rebooted[k] {
                *d = Distrust::Restarted;
                self.cx.health.forget(k);
            }
            if let Some(h) = self.cx.health.get(k)
                && d.cleared_by(h.variance, self.cx.mission.safety.max_variance)
            {
                *d = Distrust::No;
            }
        }
        // Read once a tick: the machine judges them, the law tick steers on them.
        let now = Instant::now();
        for (k, s) in self.samples.iter_mut().enumerate() {
            if self.distrusted[k] == Distrust::No {
                *s = self.cx.source.latest(k);
            }
        }
        (0..self.cx.flyers.len())
            .map(|k| {
                let h = self.cx.health.get(k);
                Observed {
                    sample: self.samples[self.cx.flyers[k].spec.object].map(|s| Seen {
                        p: s.p,
                        v: s.v,
                        age: age(now, &s),
                    }),
                    link_dead: self.failed[k].take(),
                    refused: self.refused[k].take(),
                    supervisor: h.map(|h| h.info),
                    vbat: h.map(|h| h.vbat),
                    variance: h.map(|h| h.variance),
                    reconnected: std::mem::take(&mut self.back[k]),
                    rebooted: std::mem::take(&mut self.rebooted[k]),
                    restarted: restarted[k],
                }
            })
            .collect()
    }

    /// A link back after the machine stopped waiting for it (it should not be: the
    /// reconnector's window ends first): a drone lost in the air is landed all the same, or
    /// stopped after an emergency stop (one whose firmware restarted is on the floor).
    async fn late_returns(&mut self) {
        let finals = self.machine.final_states();
        let mut up = Vec::new();
        for b in self.again.back() {
            let f = &self.cx.flyers[b.k];
            f.reconnected(b.linked);
            if finals[b.k] == FinalState::Lost && f.spec.flown && !b.rebooted {
                warn!(drone = %f.spec.name, "its link came back late");
                up.push(b.k);
            }
        }
        if up.is_empty() {
            return;
        }
        if self.machine.emergency_stopped() {
            let stops: Vec<_> = up.iter().map(|&k| (k, Action::EmergencyStop)).collect();
            carry_out(self.cx.flyers, &stops, self.cx.mission, self.cx.airborne).await;
        } else {
            land_after_failure(self.cx.flyers, up, self.cx.mission).await;
        }
    }

    fn entered(&mut self, phase: Phase) {
        info!("phase: {}", phase.name());
        if phase == Phase::Takeoff {
            self.pinger = pinger(self.cx.flyers);
            if self.cx.mission.safety.estop_keepalive {
                self.keepalive = Some(keepalive(self.cx.flyers));
            }
        }
        if phase == Phase::Done {
            self.pinger = None;
        }
        if matches!(phase, Phase::Done | Phase::EmergencyStop) {
            // The emergency stop itself, or the end: the watchdog's keepalive stops.
            self.keepalive = None;
        }
        self.record.phase(phase);
    }

    /// A law tick: every object's newest sample into the law, the filter, the setpoints out.
    async fn law_tick(
        &mut self,
        law: &LawTick,
        summary: &mut FlightSummary,
    ) -> Result<(), FlightError> {
        let now = Instant::now();
        for (k, f) in self.cx.flyers.iter().enumerate() {
            if let Some(h) = self.cx.health.get(k) {
                self.steer.uncertain(f.spec.object, h.variance);
            }
        }
        for (k, s) in self.samples.iter().enumerate() {
            if let Some(s) = s {
                let lead = self.cx.lead.get(k).copied().unwrap_or(0.0);
                self.steer
                    .observe(law.tick, k, (s.p, s.v), age(now, s), lead);
            }
        }
        let t = self.steer.time(law.tick);
        self.law_time = t;
        self.steer.tick(law.tick, &law.status)?;
        summary.separation.observe(self.steer.filtered());
        summary.metrics.observe(
            &self.cx.mission.law,
            t,
            &self.steer.states,
            &self.steer.obstacles,
            &self.steer.active,
        );
        let failed = send_setpoints(
            self.cx.flyers,
            &self.agents,
            &self.steer.setpoints,
            &mut self.opened,
        )
        .await;
        for (i, why) in failed {
            self.steer.unsent(i);
            if let Some(k) = self.agents[i] {
                match why {
                    Unsent::Link(e) => self.failed[k].get_or_insert(e),
                    Unsent::Refused(e) => self.refused[k].get_or_insert(e),
                };
            }
        }
        summary.saturated_commands = self.steer.clipped;
        summary.ticks += 1;
        self.record.law_tick(
            law.tick,
            t,
            &self.names,
            &self.steer,
            self.steer.filtered(),
            &law.status,
        );
        Ok(())
    }

    /// Every tenth tick: the lowest battery, and `/health` and `/link` on the recording.
    async fn health(&mut self, tick: u64, summary: &mut FlightSummary) {
        let t = tick as f64 / self.cx.mission.rate_hz;
        let mut h = Vec::new();
        for (k, f) in self.cx.flyers.iter().enumerate() {
            if let Some(r) = self.cx.health.get(k) {
                summary.lowest_battery_v = summary.lowest_battery_v.min(r.vbat);
                h.push(super::records::HealthRecord {
                    name: &f.spec.name,
                    vbat: r.vbat,
                    supervisor_info: r.info,
                    supervisor: super::supervisor::flags(r.info),
                    variance: r.variance,
                });
            }
        }
        if !self.record.on() {
            return;
        }
        self.record
            .write("/health", &serde_json::json!({"t": t, "crazyflies": h}));
        let stats = futures::future::join_all(
            self.cx
                .flyers
                .iter()
                .map(|f| async { f.link().link_statistics().await }),
        )
        .await;
        let links: Vec<_> = self
            .cx
            .flyers
            .iter()
            .zip(&stats)
            .filter_map(|(f, s)| {
                s.as_ref().map(|s| super::records::LinkRecord {
                    name: &f.spec.name,
                    link_quality: s.link_quality,
                    uplink_rate: s.uplink_rate,
                    downlink_rate: s.downlink_rate,
                    radio_send_rate: s.radio_send_rate,
                    avg_retries: s.avg_retries,
                    power_detector_rate: s.power_detector_rate,
                    rssi_dbm: s.rssi,
                })
            })
            .collect();
        if !links.is_empty() {
            self.record
                .write("/link", &serde_json::json!({"t": t, "crazyflies": links}));
        }
    }

    fn report(&self, summary: &FlightSummary) {
        let Some(p) = &self.cx.opts.progress else {
            return;
        };
        let lowest = (0..self.cx.flyers.len())
            .filter_map(|k| self.cx.health.get(k).map(|h| h.vbat))
            .fold(f64::NAN, f64::min);
        let _ = p.send(Progress {
            phase: self.machine.phase(),
            law_time: self.law_time,
            connected: summary.connected,
            min_distance: summary.metrics.min_pair_distance_m,
            lowest_battery: lowest,
        });
    }
}

/// Fills the summary's final states (`states[k]`: flyer k's) and its outcome.
fn finish(summary: &mut FlightSummary, mission: &Mission, flyers: &[Flyer], states: &[FinalState]) {
    for name in mission.object_names() {
        let state = flyers
            .iter()
            .position(|f| f.spec.name == name)
            .map_or(FinalState::NotFlown, |k| states[k]);
        summary.final_state.insert(name, state);
    }
    summary.outcome = FlightOutcome::of(&summary.safety_events, &summary.final_state);
}

/// Why an object's samples are not taken for now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Distrust {
    /// They are.
    No,
    /// Its link is being set up again: until its health log runs on the new link, the
    /// samples may be those of a firmware that restarted out of reach.
    Reconnecting,
    /// Its firmware restarted: it logs its boot estimate, zero, until its sensors are
    /// calibrated (the stabilizer, the estimator with it, waits for them), and then its
    /// Kalman filter converges from its initial uncertainty.
    Restarted,
}

impl Distrust {
    /// Whether a health reading of the Kalman variance `variance` (m^2) ends it: any
    /// reading on the new link for a reconnection; for a restart, one within `max_variance`
    /// and above zero (a Kalman filter that has not run yet reads exactly zero: the default
    /// estimator runs until the station's `stabilizer.estimator` takes effect, with the
    /// stabilizer, after the calibration; a running one keeps its variances above 1e-6).
    fn cleared_by(self, variance: f64, max_variance: f64) -> bool {
        match self {
            Distrust::No | Distrust::Reconnecting => true,
            Distrust::Restarted => variance > 0.0 && variance <= max_variance,
        }
    }
}

#[cfg(test)]
mod distrust_tests {
    use super::Distrust;

    #[test]
    fn a_restart_is_trusted_again_only_by_a_running_kalman_filter_as_sure_as_a_fix() {
        let max = 0.001;
        // Not yet running (zero), its initial uncertainty, converging, converged.
        let r = Distrust::Restarted;
        assert!(!r.cleared_by(0.0, max));
        assert!(!r.cleared_by(10_000.0, max));
        assert!(!r.cleared_by(0.01, max));
        assert!(!r.cleared_by(f64::NAN, max));
        assert!(r.cleared_by(1e-5, max));
        // A reconnection: any reading on the new link.
        assert!(Distrust::Reconnecting.cleared_by(0.0, max));
        assert!(Distrust::Reconnecting.cleared_by(10_000.0, max));
        assert!(Distrust::Restarted > Distrust::Reconnecting);
    }
}
