//! The `cfbridge` command line.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

use cfbridge::bench;
use cfbridge::check::CheckOutcome;
use cfbridge::mission::Mission;
use cfbridge::sim_server::{self, SimServerOptions};
use cfbridge::station::flight::{FlightOptions, FlightSummary, Operator, Phase, Progress, fly};
use cfbridge::station::output::OutputMode;
use cfbridge::station::transport::Transport;
use std::sync::Arc;

/// `println!` that never panics: a closed standard output (`cfbridge ... | head`) is
/// ignored, so the command goes on to its own exit status; any other write error returns.
macro_rules! outln {
    () => {
        quiet_pipe(writeln!(std::io::stdout().lock()))?
    };
    ($($t:tt)*) => {
        quiet_pipe(writeln!(std::io::stdout().lock(), $($t)*))?
    };
}

/// `print!` that never panics (see [`outln`]).
macro_rules! out {
    ($($t:tt)*) => {
        quiet_pipe(write!(std::io::stdout().lock(), $($t)*))?
    };
}

/// `eprintln!` that never panics and never fails: with standard error closed (a dropped ssh
/// session) a message is lost, never the flight's handling of a signal.
macro_rules! errln {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stderr().lock(), $($t)*);
    }};
}

/// A write's result, a closed pipe counted as success.
fn quiet_pipe(r: std::io::Result<()>) -> std::io::Result<()> {
    match r {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r,
    }
}

/// Ground station for swarms of Crazyflies flying a collision-free formation.
#[derive(Debug, Parser)]
#[command(name = "cfbridge", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Validate a mission file and check its gains against Theorem 1.
    ///
    /// Exit status: 0 when every condition holds, 1 when one fails, 2 when the file is invalid.
    Check {
        /// The mission file (TOML).
        mission: PathBuf,
        /// Print JSON: {"ok", "eigenvalues", "conditions", "errors"}.
        #[arg(long)]
        json: bool,
    },
    /// Fly a mission with the Crazyflies at its URIs (Crazyradio, or udp:// simulators).
    Fly {
        /// The mission file (TOML).
        mission: PathBuf,
        #[command(flatten)]
        flight: FlightArgs,
    },
    /// Fly a mission against virtual Crazyflies in this process (each radio:// URI becomes
    /// the sim:// one with the same address), in virtual time unless --realtime.
    Sim {
        /// The mission file (TOML).
        mission: PathBuf,
        /// Run on the wall clock instead of virtual time.
        #[arg(long)]
        realtime: bool,
        /// Physics of the virtual Crazyflies.
        #[arg(long, value_enum, default_value_t = Physics::Quadrotor)]
        physics: Physics,
        /// Seed of the sensor noise and the radio.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A fault on demand, times in seconds of the law phase (repeatable): loss=P,
        /// latency=MS, link-drop=NAME@T, stall=NAME@T+D, reboot=NAME@T, battery-sag=NAME@T,
        /// positioning-dropout=NAME@T+D, station-stall=T+D.
        #[arg(long = "fault", value_name = "SPEC")]
        faults: Vec<cfbridge::fault::FaultSpec>,
        /// Fly the mission once per fault of the standard matrix, in every output mode, in
        /// virtual time, and judge each run (exit 0 when every run is acceptable, 1 if not).
        #[arg(long, conflicts_with_all = ["faults", "realtime"])]
        campaign: bool,
        #[command(flatten)]
        flight: FlightArgs,
    },
    /// Run the mission's Crazyflies as virtual ones, each behind a UDP endpoint that cflib
    /// (>= 0.1.32) and CrazySim clients speak: drone k at udp://HOST:(BASE + k).
    SimServer {
        /// The mission file (TOML).
        mission: PathBuf,
        /// Port of the first drone (0: an ephemeral port for each).
        #[arg(long, default_value_t = 19850)]
        base_port: u16,
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1")]
        host: std::net::IpAddr,
        /// Physics of the virtual Crazyflies.
        #[arg(long, value_enum, default_value_t = Physics::Quadrotor)]
        physics: Physics,
        /// Seed of the sensor noise and the radio.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A fault on demand, times in seconds of the law phase, which begins for the server
        /// when the first streaming setpoint reaches a drone (repeatable): loss=P, latency=MS,
        /// link-drop=NAME@T, stall=NAME@T+D, reboot=NAME@T, battery-sag=NAME@T.
        #[arg(long = "fault", value_name = "SPEC")]
        faults: Vec<cfbridge::fault::FaultSpec>,
    },
    /// Re-run the law on a recording's inputs and compare with its commands, to the bit.
    /// Exit 0 when they agree, 1 at the first difference, 2 when the file is unreadable.
    ///
    /// With --set: the law with changed mission parameters on the recorded inputs (how the
    /// commands change), and both laws re-flown on the double integrator from the recorded
    /// law-phase start (how the metrics change).
    Replay {
        /// The recording (.mcap).
        flight: PathBuf,
        /// Change a mission key, as the mission file names it: law.mu=1.0, law.d_r=0.5,
        /// graph.kind="ring", drone[1].offset=[-0.5, 0.45, 0]. Repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<cfbridge::retune::Override>,
        /// Print the --set comparison as JSON.
        #[arg(long, requires = "set")]
        json: bool,
    },
    /// The numbers and figures of a recorded flight: pair and obstacle distances, x-y
    /// snapshots with the zones, formation error, commanded acceleration (PNG and SVG).
    Report {
        /// The recording (.mcap).
        flight: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Where the figures go [default: the recording's path without .mcap, plus -report].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Law times of the x-y snapshots, s, comma-separated [default: six, evenly spread].
        #[arg(long, value_delimiter = ',')]
        at: Vec<f64>,
        /// Only the numbers: draw no figure.
        #[arg(long)]
        no_figures: bool,
    },
    /// Write one CSV file per topic of a recording.
    Export {
        /// The recording (.mcap).
        flight: PathBuf,
        /// The folder to write into.
        #[arg(long)]
        csv: PathBuf,
    },
    /// List the Crazyradio dongles and the Crazyflies that answer. Exit 1 when there is no
    /// dongle.
    Scan {
        /// Addresses to ask, 10 hex digits each (default E7E7E7E7E7).
        #[arg(long = "address", value_parser = parse_address)]
        addresses: Vec<[u8; 5]>,
        /// Print JSON: {"radios": [..], "crazyflies": [..]}.
        #[arg(long)]
        json: bool,
    },
    /// Measure how fast cfbridge's parts run.
    Bench {
        #[command(subcommand)]
        target: BenchTarget,
    },
}

fn parse_address(s: &str) -> std::result::Result<[u8; 5], String> {
    let s = s.trim_start_matches("0x");
    if s.len() != 10 || !s.chars().all(|c| c.is_ascii_hexdigit()) {
        return Err(format!("`{s}` is not 10 hex digits"));
    }
    let mut a = [0u8; 5];
    for (k, b) in a.iter_mut().enumerate() {
        *b = u8::from_str_radix(&s[2 * k..2 * k + 2], 16).map_err(|e| e.to_string())?;
    }
    Ok(a)
}

#[derive(Debug, Clone, clap::Args)]
struct FlightArgs {
    /// Output mode (overrides the mission's).
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// Seconds a connecting Crazyflie may stay silent (overrides the mission's; default 10); a
    /// connect that keeps answering may take six times as long.
    #[arg(long)]
    connect_timeout: Option<f64>,
    /// Folder of the TOC cache [fly: cache/toc; sim: none, so that every dry run connects
    /// the same way and the same seed flies the same flight].
    #[arg(long)]
    toc_cache: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Where to record the flight (default flights/<UTC time>-<mission>.mcap).
    #[arg(long, conflicts_with = "no_record")]
    record: Option<PathBuf>,
    /// Do not record the flight.
    #[arg(long)]
    no_record: bool,
    /// Replace the --record file if it exists (by default an existing file is refused, and
    /// a default name that is taken gets -2, -3, ...).
    #[arg(long, requires = "record")]
    overwrite: bool,
    /// Fly a mission that `cfbridge check` refuses (a Theorem 1 condition or the separation
    /// condition fails).
    #[arg(long)]
    force: bool,
}

impl FlightArgs {
    /// Whether to refuse `mission` before anything connects: `check` refuses it and
    /// `--force` was not given. Says why on standard error.
    fn refuses(&self, mission: &Mission) -> bool {
        let Some(why) = cfbridge::check::refusal(mission) else {
            return false;
        };
        if self.force {
            errln!("warning: `cfbridge check` refuses this mission; flying it (--force):\n{why}");
            return false;
        }
        errln!("error: `cfbridge check` refuses this mission (--force flies it anyway):\n{why}");
        true
    }
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Mode {
    /// Full-state setpoints (Mellinger controller).
    FullState,
    /// Velocity-world setpoints.
    Velocity,
    /// Roll, pitch, yaw rate and thrust.
    Attitude,
}

impl From<Mode> for OutputMode {
    fn from(m: Mode) -> Self {
        match m {
            Mode::FullState => OutputMode::FullState,
            Mode::Velocity => OutputMode::Velocity,
            Mode::Attitude => OutputMode::Attitude,
        }
    }
}

impl FlightArgs {
    /// The flight options: the command line over the mission's [station] over the defaults;
    /// `default_cache` is the TOC cache used when none is given; `flush` says which clocks
    /// decide when the recording is flushed.
    fn options(
        &self,
        mission: &Mission,
        default_cache: Option<&str>,
        flush: cfbridge::record::Flush,
    ) -> Result<FlightOptions> {
        let defaults = FlightOptions::default();
        let timeout = self
            .connect_timeout
            .or(mission.station.connect_timeout)
            .unwrap_or(defaults.connect_timeout.as_secs_f64());
        anyhow::ensure!(
            timeout.is_finite() && timeout > 0.0,
            "--connect-timeout must be a positive number of seconds"
        );
        let output = match (self.mode, mission.station.output.as_deref()) {
            (Some(m), _) => m.into(),
            (None, Some("velocity")) => OutputMode::Velocity,
            (None, Some("attitude")) => OutputMode::Attitude,
            (None, _) => OutputMode::FullState,
        };
        let recorder = if self.no_record {
            None
        } else {
            use cfbridge::record::Recorder;
            let recorder = match &self.record {
                Some(path) if self.overwrite => Recorder::create(path, flush)?,
                Some(path) => Recorder::create_new(path, flush)?,
                None => {
                    Recorder::create_unique(cfbridge::record::default_path(&mission.name), flush)?
                }
            };
            Some(Arc::new(std::sync::Mutex::new(recorder)))
        };
        Ok(FlightOptions {
            output,
            connect_timeout: Duration::from_secs_f64(timeout),
            toc_cache: self
                .toc_cache
                .clone()
                .or_else(|| default_cache.map(PathBuf::from)),
            min_battery: mission.station.min_battery.unwrap_or(defaults.min_battery),
            recorder,
            ..defaults
        })
    }
}

/// Closes the flight's recording (also after a failed flight: what was recorded stays).
fn close_recording(opts: &FlightOptions) {
    let Some(rec) = &opts.recorder else { return };
    let Ok(mut r) = rec.lock() else { return };
    match r.finish() {
        Ok(path) => errln!("recorded to {}", path.display()),
        Err(e) => errln!("warning: recording not closed cleanly: {e}"),
    }
}

/// A live status line on stderr (hidden when stderr is not a terminal): phase, mission time,
/// drones connected, smallest distance so far, lowest battery.
fn status_line() -> tokio::sync::watch::Sender<Progress> {
    let (tx, mut rx) = tokio::sync::watch::channel(Progress::default());
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {elapsed_precise} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    tokio::spawn(async move {
        while rx.changed().await.is_ok() {
            let p = *rx.borrow();
            let dist = if p.min_distance.is_finite() {
                format!("{:.3} m", p.min_distance)
            } else {
                "-".into()
            };
            let vbat = if p.lowest_battery.is_nan() {
                "-".into()
            } else {
                format!("{:.2} V", p.lowest_battery)
            };
            bar.set_message(format!(
                "{:?} | law t {:>5.1} s | {} connected | closest pair {dist} | lowest battery {vbat}",
                p.phase, p.law_time, p.connected
            ));
            bar.tick();
            if p.phase == Phase::Done {
                bar.finish_and_clear();
                break;
            }
        }
    });
    tx
}

/// The operator's signals: SIGINT (Ctrl-C), SIGTERM (`kill`, `timeout`, `docker stop`) or
/// SIGHUP (a dropped ssh session) once: land everyone; any of them again: emergency stop.
fn operator_from_signals() -> tokio::sync::watch::Receiver<Operator> {
    let (tx, rx) = tokio::sync::watch::channel(Operator::Fly);
    tokio::spawn(async move {
        let mut signals = Signals::new();
        let first = signals.next().await;
        let _ = tx.send(Operator::Land);
        errln!("{first}: landing every drone (again: emergency stop)");
        let second = signals.next().await;
        let _ = tx.send(Operator::EmergencyStop);
        errln!("{second}: EMERGENCY STOP");
    });
    rx
}

/// The signals that end a flight.
struct Signals {
    #[cfg(unix)]
    streams: Vec<(tokio::signal::unix::Signal, &'static str)>,
}

impl Signals {
    #[cfg(unix)]
    fn new() -> Signals {
        use tokio::signal::unix::{SignalKind, signal};
        let mut streams = Vec::new();
        for (kind, name) in [
            (SignalKind::interrupt(), "SIGINT (Ctrl-C)"),
            (SignalKind::terminate(), "SIGTERM"),
            (SignalKind::hangup(), "SIGHUP"),
        ] {
            match signal(kind) {
                Ok(s) => streams.push((s, name)),
                Err(e) => errln!("warning: cannot watch {name}: {e}"),
            }
        }
        Signals { streams }
    }

    #[cfg(not(unix))]
    fn new() -> Signals {
        Signals {}
    }

    /// Waits for the next signal and names it.
    #[cfg(unix)]
    async fn next(&mut self) -> &'static str {
        let waits = self.streams.iter_mut().map(|(s, name)| {
            Box::pin(async move {
                s.recv().await;
                *name
            })
        });
        let waits: Vec<_> = waits.collect();
        if waits.is_empty() {
            return std::future::pending().await;
        }
        futures::future::select_all(waits).await.0
    }

    #[cfg(not(unix))]
    async fn next(&mut self) -> &'static str {
        let _ = tokio::signal::ctrl_c().await;
        "Ctrl-C"
    }
}

fn print_summary(s: &FlightSummary, json: bool) -> Result<()> {
    if json {
        outln!("{}", serde_json::to_string_pretty(s)?);
        return Ok(());
    }
    outln!(
        "mission `{}` flown ({}; {} Crazyflies, {} law ticks)",
        s.mission,
        s.output,
        s.connected,
        s.ticks
    );
    print_metrics(&s.metrics)?;
    print_separation(&s.separation)?;
    outln!("  lowest battery           {:.2} V", s.lowest_battery_v);
    if s.safety_events.is_empty() {
        outln!("  safety events            none");
    }
    for e in &s.safety_events {
        outln!("  safety: {e}");
    }
    let states: Vec<String> = s
        .final_state
        .iter()
        .map(|(name, state)| format!("{name} {}", state.name()))
        .collect();
    outln!("  final state              {}", states.join(", "));
    outln!(
        "  outcome                  {} (exit {})",
        s.outcome.name(),
        s.outcome.exit_code()
    );
    Ok(())
}

fn print_separation(s: &cfbridge::separation::SeparationSummary) -> Result<()> {
    if s.mode == cfbridge::separation::FilterMode::Off {
        outln!("  separation filter        off (the paper's law alone)");
        return Ok(());
    }
    outln!(
        "  separation filter        {}, min_distance {} m: changed {} ticks, largest change {:.2} m/s^2, largest slack {:.3} m/s^2",
        s.mode.name(),
        s.min_distance,
        s.ticks_changed,
        s.largest_change,
        s.largest_slack
    );
    if s.infeasible_ticks + s.sweep_limit_ticks + s.braking_ticks > 0 {
        outln!(
            "  separation trouble       {} ticks infeasible, {} at the solver's sweep limit, {} braking",
            s.infeasible_ticks,
            s.sweep_limit_ticks,
            s.braking_ticks
        );
    }
    Ok(())
}

fn print_metrics(m: &cfbridge::metrics::FlightMetrics) -> Result<()> {
    if m.min_pair_distance_m.is_finite() {
        outln!(
            "  smallest pair distance   {:.3} m ({} - {} at {:.2} s)",
            m.min_pair_distance_m,
            m.min_pair.0,
            m.min_pair.1,
            m.min_pair.2
        );
    } else {
        outln!("  smallest pair distance   none (fewer than two agents, or no law tick)");
    }
    if m.min_obstacle_distance_m.is_finite() {
        outln!(
            "  smallest obstacle dist.  {:.3} m",
            m.min_obstacle_distance_m
        );
    } else {
        outln!("  smallest obstacle dist.  none (no obstacle, or no law tick)");
    }
    match m.formation_time_s {
        Some(t) => outln!("  in formation (0.05 m)    at {t:.2} s"),
        None => outln!("  in formation (0.05 m)    never"),
    }
    if let Some(e) = m.error_before_first_move_m {
        outln!("  error before first move  {e:.3} m");
    }
    outln!(
        "  final formation error    {:.3} m",
        m.final_formation_error_m
    );
    outln!("  fastest agent            {:.2} m/s", m.max_speed_mps);
    outln!(
        "  pairs closer than {} m  {}",
        cfbridge::metrics::COLLISION_DISTANCE,
        m.pairs_below_collision_distance
    );
    Ok(())
}

fn print_retune(r: &cfbridge::retune::Retune) -> Result<()> {
    let sets = r.set.join(", ");
    if !r.law_changed {
        outln!(
            "note: with {sets} the law, its rate and the separation filter are the recorded ones (only the law's keys: gains, zones, graph, shape, offsets, reference, rate, and separation.* and the geofence, change a replay)"
        );
    }
    let c = &r.commands;
    outln!(
        "commands of the law with {sets}, on the {} recorded ticks:",
        c.ticks
    );
    match (&c.first, &c.max_at) {
        (Some((tick, t, who)), Some((mtick, mt, mwho))) => {
            outln!(
                "  changed at {} ticks, first at tick {tick} ({t:.2} s, {who})",
                c.ticks_changed
            );
            outln!(
                "  largest change of u      {:.3} m/s^2 (tick {mtick}, {mt:.2} s, {mwho}); mean {:.3} m/s^2",
                c.max_change_mps2,
                c.mean_change_mps2
            );
        }
        _ => outln!("  unchanged: every command the same as recorded"),
    }
    outln!(
        "re-flown on the double integrator from the recorded law-phase start ({:.2} s):",
        r.reflown_s
    );
    type Row = (
        &'static str,
        fn(&cfbridge::metrics::FlightMetrics) -> String,
    );
    let rows: [Row; 6] = [
        ("smallest pair distance, m", |m| {
            if m.min_pair_distance_m.is_finite() {
                format!(
                    "{:.3} ({}-{} {:.2} s)",
                    m.min_pair_distance_m, m.min_pair.0, m.min_pair.1, m.min_pair.2
                )
            } else {
                "none".into()
            }
        }),
        ("smallest obstacle dist., m", |m| {
            if m.min_obstacle_distance_m.is_finite() {
                format!("{:.3}", m.min_obstacle_distance_m)
            } else {
                "none".into()
            }
        }),
        ("in formation (0.05 m), s", |m| {
            m.formation_time_s
                .map_or("never".into(), |t| format!("{t:.2}"))
        }),
        ("final formation error, m", |m| {
            format!("{:.3}", m.final_formation_error_m)
        }),
        ("fastest agent, m/s", |m| format!("{:.2}", m.max_speed_mps)),
        ("pairs closer than 0.1 m", |m| {
            m.pairs_below_collision_distance.to_string()
        }),
    ];
    outln!(
        "  {:<28}{:<28}{:<28}with {sets}",
        "",
        "recorded flight",
        "re-flown"
    );
    for (name, f) in rows {
        outln!(
            "  {name:<28}{:<28}{:<28}{}",
            f(&r.recorded),
            f(&r.reflown),
            f(&r.reflown_with_set)
        );
    }
    Ok(())
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Physics {
    /// 6-DOF quadrotor with the onboard controller.
    Quadrotor,
    /// The paper's double integrator.
    PointMass,
}

impl From<Physics> for cfbridge_sim::vehicle::Model {
    fn from(p: Physics) -> Self {
        match p {
            Physics::Quadrotor => cfbridge_sim::vehicle::Model::Quadrotor,
            Physics::PointMass => cfbridge_sim::vehicle::Model::PointMass,
        }
    }
}

#[derive(Debug, Subcommand)]
enum BenchTarget {
    /// The control loop: processing time of one tick at 10 and 50 drones, and the time to
    /// connect 10 simulated drones in real time, without and with the TOC cache.
    Loop {
        /// Print JSON: {"tick_us": {N: {"p50", "p99"}}, "tick_us_recording": {N: {..}},
        /// "connect_s": {"cold", "warm"}}.
        #[arg(long)]
        json: bool,
    },
    /// Virtual Crazyflies: drone-steps per second (1 to 1000 drones, quadrotor physics and
    /// firmware, no radio) and the real-time factor of 10 drones through crazyflie-lib.
    Sim {
        /// Print JSON: {"drone_steps_per_s": {N: ..}, "realtime_factor_10_drones_full_stack": ..}.
        #[arg(long)]
        json: bool,
        /// Wall time to spend on each drone-steps measurement, milliseconds.
        #[arg(long, default_value_t = 300)]
        budget_ms: u64,
    },
    /// Replay and report on a recorded point-mass flight (targets: replay at least 100 times
    /// faster than the flight, report under 2 s).
    Replay {
        /// Print JSON: {"drones", "flight_s", "replay_s", "replay_speedup", "report_s",
        /// "report_with_figures_s"}.
        #[arg(long)]
        json: bool,
        /// Agents in the recorded flight.
        #[arg(long, default_value_t = 10)]
        drones: usize,
        /// How long they hold the formation, s.
        #[arg(long, default_value_t = 30.0)]
        hold_s: f64,
        /// Keep the recording there, and its figures beside it in <name>-report/ (both are
        /// deleted otherwise).
        #[arg(long)]
        keep: Option<PathBuf>,
    },
    /// The centralised separation filter on crossing scenes (agents on a circle swapping to
    /// the antipodal spots) of 4, 10, 50 and 100 agents (targets: 50 agents p99 <= 1 ms,
    /// 4 agents p50 <= 20 us).
    Filter {
        /// Print JSON: {"filter_step_us": {N: {"p50", "p99"}}, "scenes": ..}.
        #[arg(long)]
        json: bool,
    },
    /// One law step (grid and direct double sum) for 4 to 10 000 drones.
    Law {
        /// Print JSON: {"law_step_us": {N: us}, "direct_step_us": {N: us}}.
        #[arg(long)]
        json: bool,
        /// Wall time to spend on each measurement, milliseconds.
        #[arg(long, default_value_t = 300)]
        budget_ms: u64,
    },
}

use cfbridge::station::events::{EXIT_FAILED_IN_AIR, EXIT_REFUSED};
use cfbridge::station::flight::FlightError;

/// The exit status of `replay`, `replay --set`, `report` and `export` when the recording
/// ends early (damaged, cut short), and of `replay` when it holds no law tick: what they
/// verified, used or wrote is less than a whole flight.
const EXIT_INCOMPLETE: u8 = 3;

/// Whether `e` is a write to a closed pipe.
fn broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Prints the summary; a closed pipe does not change the flight's exit status.
fn report_summary(s: &FlightSummary, json: bool) -> Result<()> {
    match print_summary(s, json) {
        Err(e) if !broken_pipe(&e) => Err(e),
        _ => Ok(()),
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_env("CFBRIDGE_LOG").unwrap_or_else(|_| EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(code) => code,
        // The reader went away (`| head`): nothing more to say, and no one to say it to.
        Err(e) if broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            errln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// A flight that failed: after take-off (its drones were landed first) it is said here and
/// exits [`EXIT_FAILED_IN_AIR`]; before, the error goes up (exit 2).
fn failed(e: anyhow::Error) -> Result<ExitCode> {
    match e.downcast_ref::<FlightError>() {
        Some(FlightError::InAir { .. }) => {
            errln!("error: {e:#}");
            Ok(ExitCode::from(EXIT_FAILED_IN_AIR))
        }
        _ => Err(e),
    }
}

/// `cfbridge replay FLIGHT`: the outcome said, and its exit code.
fn replay_flight(flight: &std::path::Path) -> Result<ExitCode> {
    let r = cfbridge::replay::replay(flight)?;
    if let Some(revision) = &r.filter_unchecked {
        errln!(
            "{}: flown with revision {revision} of the separation filter, this build runs revision {}: the law's commands are compared, the filtered ones are not",
            flight.display(),
            cfbridge::separation::REVISION
        );
    }
    if let Some(why) = &r.truncated {
        errln!(
            "{}: the recording ends early ({why}): replayed the {} complete ticks",
            flight.display(),
            r.ticks
        );
    }
    let compared = if r.filter_unchecked.is_some() {
        "every law command bit-exact (the filtered ones not compared)"
    } else {
        "every command bit-exact"
    };
    match r.mismatch {
        None if r.truncated.is_some() || r.ticks == 0 => {
            outln!(
                "replayed {} ticks, {compared}, of an incomplete recording",
                r.ticks
            );
            Ok(ExitCode::from(EXIT_INCOMPLETE))
        }
        None => {
            outln!("replayed {} ticks: {compared}", r.ticks);
            Ok(ExitCode::SUCCESS)
        }
        Some((tick, t, drone, field, rec, rep)) => {
            outln!(
                "first difference at tick {tick} (law time {t:.2} s), {drone} {field}: recorded {rec}, replayed {rep}"
            );
            Ok(ExitCode::from(1))
        }
    }
}

/// `cfbridge sim`: the mission against virtual Crazyflies in this process, with its faults.
fn sim(
    mission: &std::path::Path,
    realtime: bool,
    physics: Physics,
    seed: u64,
    faults: &[cfbridge::fault::FaultSpec],
    flight: &FlightArgs,
) -> Result<ExitCode> {
    let mut mission = Mission::load(mission)?;
    let faults = cfbridge::fault::Faults::resolve(faults, &mission, true)?;
    if flight.refuses(&mission) {
        return Ok(ExitCode::from(EXIT_REFUSED));
    }
    let (runtime, flush) = sim_runtime(realtime)?;
    // No disk cache by default: a warm cache connects sooner in virtual time and so
    // shifts the whole flight.
    let mut opts = flight.options(&mission, None, flush)?;
    opts.station_stall = faults.station_stall;
    let wall = std::time::Instant::now();
    let summary = runtime.block_on(async {
        // Every Crazyflie now answers at its simulator address.
        let world = sim_server::simulate_with(&mut mission, physics.into(), seed, &faults)?;
        let mut opts = opts.clone();
        opts.operator = Some(operator_from_signals());
        opts.progress = Some(status_line());
        let transport = Arc::new(Transport::new(Some(world.clone())));
        let summary = fly(&mission, transport, &opts).await;
        let left = world.faults_left();
        if left > 0 {
            tracing::warn!(
                "{left} of the --fault effects never happened: the law phase ended (or never began) before their time"
            );
        }
        anyhow::Ok(summary?)
    });
    close_recording(&opts);
    let summary = match summary {
        Ok(s) => s,
        Err(e) => return failed(e),
    };
    report_summary(&summary, flight.json)?;
    tracing::info!(
        "simulated {:.1} s in {:.2} s of wall time",
        mission.duration(),
        wall.elapsed().as_secs_f64()
    );
    Ok(ExitCode::from(summary.outcome.exit_code()))
}

/// `cfbridge sim --campaign`: the fault matrix in virtual time, a row per run as it ends.
fn campaign(
    mission: &std::path::Path,
    physics: Physics,
    seed: u64,
    flight: &FlightArgs,
) -> Result<ExitCode> {
    let mission = Mission::load(mission)?;
    if flight.refuses(&mission) {
        return Ok(ExitCode::from(EXIT_REFUSED));
    }
    let (runtime, flush) = sim_runtime(false)?;
    let mut opts = flight.options(&mission, None, flush)?;
    opts.recorder = None;
    let json = flight.json;
    if !json {
        outln!(
            "{:<34} {:<10} {:>6}  {:<5} final states / why",
            "fault",
            "mode",
            "pair m",
            "ok"
        );
    }
    let row = |r: &cfbridge::campaign::Run| {
        if json {
            return;
        }
        let states: Vec<String> = (r.final_state.iter())
            .map(|(n, s)| format!("{n} {}", s.name()))
            .collect();
        let verdict = if r.ok { "ok" } else { "NOT" };
        let _ = writeln!(
            std::io::stdout(),
            "{:<34} {:<10} {:>6.3}  {verdict:<5} {}",
            r.fault,
            r.mode,
            r.min_pair_distance_m,
            states.join(", ")
        );
        for w in &r.why {
            let _ = writeln!(std::io::stdout(), "{:>58}{w}", "");
        }
    };
    let model: cfbridge_sim::vehicle::Model = physics.into();
    let c = runtime.block_on(cfbridge::campaign::run(&mission, model, seed, &opts, row))?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&c)?);
    } else {
        let bad = c.runs.iter().filter(|r| !r.ok).count();
        outln!("{} runs, {bad} not acceptable", c.runs.len());
    }
    Ok(ExitCode::from(if c.ok { 0 } else { 1 }))
}

/// The runtime of `cfbridge sim` and the recording's flush clocks. The clock: real, or virtual
/// (a paused runtime), where the wall clock must not decide the recording's chunk boundaries
/// either: the same seed then records the same file, byte for byte.
fn sim_runtime(realtime: bool) -> Result<(tokio::runtime::Runtime, cfbridge::record::Flush)> {
    let (runtime, flush) = if realtime {
        (
            tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build(),
            cfbridge::record::Flush::WallAndLogTime,
        )
    } else {
        (
            tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .start_paused(true)
                .build(),
            cfbridge::record::Flush::LogTime,
        )
    };
    Ok((runtime.context("cannot start the async runtime")?, flush))
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Check { mission, json } => {
            let outcome = CheckOutcome::run(&mission);
            if json {
                outln!("{}", outcome.json());
            } else if let CheckOutcome::Invalid { .. } = outcome {
                errln!("{}", outcome.text().trim_end());
            } else {
                out!("{}", outcome.text());
            }
            Ok(ExitCode::from(outcome.exit_code()))
        }
        Command::Fly { mission, flight } => {
            let mission = Mission::load(&mission)?;
            if flight.refuses(&mission) {
                return Ok(ExitCode::from(EXIT_REFUSED));
            }
            let opts = flight.options(
                &mission,
                Some("cache/toc"),
                cfbridge::record::Flush::WallAndLogTime,
            )?;
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .context("cannot start the async runtime")?;
            let summary = runtime.block_on(async {
                let mut opts = opts.clone();
                opts.operator = Some(operator_from_signals());
                opts.progress = Some(status_line());
                fly(&mission, Arc::new(Transport::new(None)), &opts).await
            });
            close_recording(&opts);
            let summary = match summary {
                Ok(s) => s,
                Err(e) => return failed(e.into()),
            };
            report_summary(&summary, flight.json)?;
            Ok(ExitCode::from(summary.outcome.exit_code()))
        }
        Command::Sim {
            mission,
            physics,
            seed,
            campaign: true,
            flight,
            ..
        } => campaign(&mission, physics, seed, &flight),
        Command::Sim {
            mission,
            realtime,
            physics,
            seed,
            faults,
            flight,
            ..
        } => sim(&mission, realtime, physics, seed, &faults, &flight),
        Command::Replay { flight, set, json } if !set.is_empty() => {
            let log = cfbridge::flight_log::FlightLog::load(&flight)?;
            if let Some(why) = &log.truncated {
                errln!(
                    "{}: the recording ends early ({why}): using the {} complete law ticks",
                    flight.display(),
                    log.ticks.len()
                );
            }
            let r = cfbridge::retune::retune(&log, &set)?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print_retune(&r)?;
            }
            Ok(ExitCode::from(if log.truncated.is_some() {
                EXIT_INCOMPLETE
            } else {
                0
            }))
        }
        Command::Replay { flight, .. } => replay_flight(&flight),
        Command::Report {
            flight,
            json,
            out,
            at,
            no_figures,
        } => {
            let log = cfbridge::flight_log::FlightLog::load(&flight)?;
            let r = cfbridge::report::report_of(&log);
            if let Some(why) = &r.truncated {
                errln!(
                    "{}: the recording ends early ({why}): recovered {} messages, {} law ticks ({:.2} s of law phase)",
                    flight.display(),
                    log.messages,
                    log.ticks.len(),
                    r.duration_s
                );
            }
            let figures = if no_figures {
                Vec::new()
            } else if log.ticks.is_empty() {
                errln!(
                    "{}: no law tick recorded (the flight ended before the law phase): no figures",
                    flight.display()
                );
                Vec::new()
            } else {
                let dir = out.unwrap_or_else(|| {
                    let mut name = flight.file_stem().unwrap_or_default().to_os_string();
                    name.push("-report");
                    flight.with_file_name(name)
                });
                let at = if at.is_empty() {
                    cfbridge::figures::default_snapshot_times(&log)
                } else {
                    at
                };
                cfbridge::figures::write_figures(&log, &dir, &at)?
            };
            if json {
                let mut v = serde_json::to_value(&r)?;
                v["figures"] = serde_json::json!(figures);
                outln!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                outln!("{} s of law phase, {} agents", r.duration_s, r.drones.len());
                print_metrics(&r.metrics)?;
                print_separation(&r.separation)?;
                for f in &figures {
                    outln!("figure: {}", f.display());
                }
            }
            Ok(ExitCode::from(if r.truncated.is_some() {
                EXIT_INCOMPLETE
            } else {
                0
            }))
        }
        Command::Export { flight, csv } => {
            let e = cfbridge::export::export_csv(&flight, &csv)?;
            if let Some(why) = &e.truncated {
                errln!(
                    "{}: the recording ends early ({why}): exported the {} messages before it",
                    flight.display(),
                    e.messages
                );
            }
            for f in &e.files {
                outln!("{}", f.display());
            }
            Ok(ExitCode::from(if e.truncated.is_some() {
                EXIT_INCOMPLETE
            } else {
                0
            }))
        }
        Command::Scan { addresses, json } => {
            let addresses = if addresses.is_empty() {
                vec![[0xE7; 5]]
            } else {
                addresses
            };
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .context("cannot start the async runtime")?;
            match runtime.block_on(cfbridge::scan::scan(&addresses)) {
                Ok(r) => {
                    if json {
                        outln!("{}", serde_json::to_string_pretty(&r)?);
                    } else {
                        for s in &r.radios {
                            outln!("Crazyradio {s}");
                        }
                        for u in &r.crazyflies {
                            outln!("Crazyflie {u}");
                        }
                        if r.crazyflies.is_empty() {
                            outln!("no Crazyflie answered");
                        }
                    }
                    Ok(ExitCode::SUCCESS)
                }
                Err(e) => {
                    errln!("error: {e}");
                    Ok(ExitCode::from(1))
                }
            }
        }
        Command::SimServer {
            mission,
            base_port,
            host,
            physics,
            seed,
            faults,
        } => {
            let mission = Mission::load(&mission)?;
            let faults = cfbridge::fault::Faults::resolve(&faults, &mission, false)?;
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .context("cannot start the async runtime")?;
            runtime.block_on(async {
                let opts = SimServerOptions {
                    host,
                    base_port,
                    model: physics.into(),
                    seed,
                    faults,
                };
                let server = sim_server::start(&mission, &opts).await?;
                for (name, ep) in &server.endpoints {
                    outln!("{name} udp://{}", ep.local);
                }
                outln!(
                    "serving {} virtual Crazyflies; Ctrl-C stops",
                    server.endpoints.len()
                );
                use std::io::Write as _;
                std::io::stdout().flush()?;
                tokio::signal::ctrl_c()
                    .await
                    .context("waiting for Ctrl-C")?;
                for (name, ep) in &server.endpoints {
                    if ep.garbage() > 0 {
                        errln!(
                            "{name}: dropped {} datagrams that were not CRTP packets",
                            ep.garbage()
                        );
                    }
                }
                anyhow::Ok(())
            })?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench {
            target:
                BenchTarget::Replay {
                    json,
                    drones,
                    hold_s,
                    keep,
                },
        } => {
            let r =
                bench::replay_bench(drones, hold_s, keep.as_deref()).map_err(anyhow::Error::msg)?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                outln!(
                    "{} drones, {:.1} s flight: replay {:.3} s ({:.0}x), report {:.3} s ({:.3} s with the figures)",
                    r.drones,
                    r.flight_s,
                    r.replay_s,
                    r.replay_speedup,
                    r.report_s,
                    r.report_with_figures_s
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench {
            target: BenchTarget::Loop { json },
        } => {
            let r = bench::loop_bench().map_err(anyhow::Error::msg)?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                for (n, p) in &r.tick_us {
                    outln!(
                        "{n:>3} drones: tick p50 {:.1} us, p99 {:.1} us",
                        p.p50,
                        p.p99
                    );
                    if let Some(q) = r.tick_us_recording.get(n) {
                        outln!(
                            "{n:>3} drones, recorded: tick p50 {:.1} us, p99 {:.1} us",
                            q.p50,
                            q.p99
                        );
                    }
                }
                for (k, s) in &r.connect_s {
                    outln!("connect 10 drones ({k}): {s:.3} s");
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench {
            target: BenchTarget::Sim { json, budget_ms },
        } => {
            let r =
                bench::sim_bench(Duration::from_millis(budget_ms)).map_err(anyhow::Error::msg)?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                outln!("{:>7}  {:>16}", "drones", "drone-steps/s");
                for (n, s) in &r.drone_steps_per_s {
                    outln!("{n:>7}  {s:>16.0}");
                }
                outln!(
                    "10 drones through crazyflie-lib, virtual time: {:.1}x real time",
                    r.realtime_factor_10_drones_full_stack
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench {
            target: BenchTarget::Filter { json },
        } => {
            let r = bench::filter_bench(&bench::FILTER_SIZES);
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                outln!("{:>7}  {:>10}  {:>10}", "agents", "p50 us", "p99 us");
                for (n, p) in &r.filter_step_us {
                    outln!("{n:>7}  {:>10.1}  {:>10.1}", p.p50, p.p99);
                }
                outln!("({} crossing scenes each)", r.scenes);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench {
            target: BenchTarget::Law { json, budget_ms },
        } => {
            let r = bench::law_bench(&bench::LAW_SIZES, Duration::from_millis(budget_ms));
            if json {
                outln!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                outln!(
                    "{:>7}  {:>14}  {:>14}  {:>8}",
                    "drones",
                    "grid us/step",
                    "direct us/step",
                    "speed-up"
                );
                for n in bench::LAW_SIZES {
                    let (g, d) = (r.law_step_us[&n], r.direct_step_us[&n]);
                    outln!("{n:>7}  {g:>14.2}  {d:>14.2}  {:>7.1}x", d / g);
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
