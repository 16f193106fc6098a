//! Benchmark scenes and the timing harness behind `cfbridge bench` (criterion's benches in
//! `benches/` use the same scenes). This is an edge module: it reads the wall clock.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::Serialize;

use crate::law::{
    Command, DroneState, FormationLaw, Gains, Graph, LawSpec, LegSpec, Reference, Shape, Snapshot,
    Workspace, ZoneTable, Zones,
};

/// Drone counts of the law benchmark.
pub const LAW_SIZES: [usize; 5] = [4, 10, 100, 1000, 10_000];

/// Cubic metres per drone in the benchmark scenes: a swarm at realistic density.
pub const VOLUME_PER_DRONE: f64 = 0.5;

/// One law benchmark scene: a law over `n` drones and the snapshot to feed it.
#[derive(Debug, Clone)]
pub struct LawScene {
    /// The law: complete graph, one leader, the paper's gains and zones, constant shape.
    pub law: FormationLaw,
    /// Drones spread uniformly in a cube of `VOLUME_PER_DRONE * n` m^3, moving at up to 0.5 m/s.
    pub drones: Vec<DroneState>,
    /// One obstacle in the middle of the cube.
    pub obstacles: Vec<Vector3<f64>>,
}

impl LawScene {
    /// The scene with `n` drones; the same `seed` gives the same scene.
    pub fn new(n: usize, seed: u64) -> LawScene {
        let mut rng = Pcg64::seed_from_u64(seed);
        let side = (VOLUME_PER_DRONE * n as f64).cbrt();
        let mut coord = |scale: f64| rng.random_range(-scale..scale);
        let drones: Vec<DroneState> = (0..n)
            .map(|_| DroneState {
                p: Vector3::new(coord(side / 2.0), coord(side / 2.0), coord(side / 2.0)),
                v: Vector3::new(coord(0.3), coord(0.3), coord(0.3)),
            })
            .collect();
        let offsets = drones.iter().map(|d| d.p).collect();
        let mut knows = vec![false; n];
        knows[0] = true;
        let law = FormationLaw::new(LawSpec {
            graph: Graph::complete(n, 1.0).expect("weight 1 is valid"),
            knows_reference: knows,
            offsets,
            shape: Shape::Constant,
            reference: Reference::new(
                [0.1, 0.0, 0.0],
                &[LegSpec {
                    to: None,
                    until: 60.0,
                }],
            )
            .expect("one hold leg is valid"),
            zones: ZoneTable::uniform(n, Zones::PAPER).expect("the paper's zones are valid"),
            gains: Gains::PAPER,
            obstacles: 1,
        })
        .expect("lengths match");
        LawScene {
            law,
            drones,
            obstacles: vec![Vector3::zeros()],
        }
    }

    /// The snapshot at law time `t`.
    pub fn snapshot(&self, t: f64) -> Snapshot<'_> {
        Snapshot {
            t,
            drones: &self.drones,
            obstacles: &self.obstacles,
        }
    }
}

/// Median time of one call of `f`, measured over batches for about `budget` of wall time.
pub fn time_per_call(budget: Duration, mut f: impl FnMut()) -> Duration {
    // Warm up and size a batch to about 2 ms.
    let start = Instant::now();
    f();
    let once = start.elapsed().max(Duration::from_nanos(20));
    let batch = ((Duration::from_millis(2).as_secs_f64() / once.as_secs_f64()) as usize).max(1);
    let mut samples = Vec::new();
    let begun = Instant::now();
    while samples.len() < 3 || (begun.elapsed() < budget && samples.len() < 1000) {
        let t = Instant::now();
        for _ in 0..batch {
            f();
        }
        samples.push(t.elapsed().as_secs_f64() / batch as f64);
    }
    samples.sort_by(f64::total_cmp);
    Duration::from_secs_f64(samples[samples.len() / 2])
}

/// Microseconds, rounded to nanoseconds.
pub fn micros(d: Duration) -> f64 {
    (d.as_secs_f64() * 1e9).round() / 1e3
}

/// The figures of `cfbridge bench law`.
#[derive(Debug, Clone, Serialize)]
pub struct LawBench {
    /// Microseconds per law step with the spatial grid, by drone count.
    pub law_step_us: BTreeMap<usize, f64>,
    /// Microseconds per law step with the direct double sum, by drone count.
    pub direct_step_us: BTreeMap<usize, f64>,
}

/// Times one law step (grid and direct) for every size in `sizes`.
pub fn law_bench(sizes: &[usize], budget: Duration) -> LawBench {
    let mut out = LawBench {
        law_step_us: BTreeMap::new(),
        direct_step_us: BTreeMap::new(),
    };
    for &n in sizes {
        let scene = LawScene::new(n, 1);
        let snap = scene.snapshot(1.0);
        let mut ws = Workspace::new();
        let mut cmds: Vec<Command> = Vec::with_capacity(n);
        let grid = time_per_call(budget, || {
            scene
                .law
                .inputs(&snap, &mut ws, &mut cmds)
                .expect("the scene matches its law");
            std::hint::black_box(&cmds);
        });
        let direct = time_per_call(budget, || {
            scene
                .law
                .inputs_direct(&snap, &mut ws, &mut cmds)
                .expect("the scene matches its law");
            std::hint::black_box(&cmds);
        });
        out.law_step_us.insert(n, micros(grid));
        out.direct_step_us.insert(n, micros(direct));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_deterministic_and_dense_as_promised() {
        let a = LawScene::new(1000, 7);
        let b = LawScene::new(1000, 7);
        assert_eq!(a.drones, b.drones);
        // About one drone per 0.5 m^3: each has a few others inside d_c on average.
        let mut ws = Workspace::new();
        let mut out = Vec::new();
        a.law.inputs(&a.snapshot(0.0), &mut ws, &mut out).unwrap();
        let touched = out.iter().filter(|c| c.gamma < 1.0).count();
        assert!(
            touched > 100 && touched < 1000,
            "{touched} drones have a neighbour in d_c"
        );
    }

    #[test]
    fn grid_missions_are_valid_and_fit_their_radios() {
        for n in [10, 50] {
            let m = crate::mission::Mission::parse(&grid_mission(n, 3.0), "grid.toml").unwrap();
            assert_eq!(m.drones.len(), n);
            assert!(crate::radio_load::loads(&m).iter().all(|l| l.fits()));
        }
    }

    #[test]
    fn sim_figures_are_measured() {
        assert!(drone_steps_per_s(2, Duration::from_millis(5)) > 0.0);
        let factor = full_stack_factor(2, 1.0).unwrap();
        assert!(factor > 0.0 && factor.is_finite());
    }

    #[test]
    fn bench_reports_every_size() {
        let r = law_bench(&[4, 10], Duration::from_millis(5));
        assert_eq!(r.law_step_us.len(), 2);
        assert!(r.direct_step_us[&10] > 0.0);
    }
}

/// Drone counts of the simulator benchmark.
pub const SIM_SIZES: [usize; 4] = [1, 10, 100, 1000];

/// The figures of `cfbridge bench sim`.
#[derive(Debug, Clone, Serialize)]
pub struct SimBench {
    /// Firmware ticks with quadrotor physics per second of wall time, one core, no radio.
    pub drone_steps_per_s: BTreeMap<usize, f64>,
    /// Virtual seconds per wall second: 10 hovering drones through crazyflie-lib over the
    /// loopback radio, each logging its state at 100 Hz and sent setpoints at 100 Hz.
    pub realtime_factor_10_drones_full_stack: f64,
}

fn takeoff_packet(height: f32, duration: f32) -> cfbridge_sim::crtp::Packet {
    let mut d = vec![7u8, 0];
    d.extend(height.to_le_bytes());
    d.extend(0f32.to_le_bytes());
    d.push(1);
    d.extend(duration.to_le_bytes());
    cfbridge_sim::crtp::Packet::new(cfbridge_sim::crtp::port::HIGH_LEVEL_COMMANDER, 0, &d)
        .expect("15 bytes")
}

/// Drone-steps per second for `n` hovering quadrotors.
pub fn drone_steps_per_s(n: usize, budget: Duration) -> f64 {
    use cfbridge_sim::vehicle::{Vehicle, VehicleConfig};
    let mut fleet: Vec<Vehicle> = (0..n)
        .map(|k| {
            let mut v = Vehicle::new(VehicleConfig {
                seed: k as u64,
                start: Vector3::new(k as f64, 0.0, 0.0),
                ..VehicleConfig::default()
            });
            for _ in 0..300 {
                v.step();
            }
            v.receive(&takeoff_packet(0.5, 1.0));
            for _ in 0..1500 {
                v.step();
            }
            v
        })
        .collect();
    let mut out = Vec::new();
    let per_call = time_per_call(budget, || {
        for v in &mut fleet {
            v.step();
            v.drain(&mut out);
            out.clear();
        }
    });
    n as f64 / per_call.as_secs_f64()
}

/// The full-stack real-time factor (see [`SimBench`]), over `virtual_s` virtual seconds.
pub fn full_stack_factor(drones: usize, virtual_s: f64) -> Result<f64, String> {
    use cfbridge_sim::link::{SimAddress, SimConnection, World, WorldConfig};
    use cfbridge_sim::vehicle::VehicleConfig;
    use crazyflie_lib::subsystems::log::LogPeriod;
    use crazyflie_lib::{Crazyflie, NoTocCache};

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .map_err(|e| e.to_string())?;
    rt.block_on(async move {
        let world = World::new(WorldConfig::default());
        let addrs: Vec<SimAddress> = (0..drones)
            .map(|k| SimAddress {
                radio: (k / 3) as u8,
                channel: 80,
                address: [0xE7, 0xE7, 0xE7, 0xE7, k as u8],
            })
            .collect();
        for (k, a) in addrs.iter().enumerate() {
            world
                .add(
                    *a,
                    VehicleConfig {
                        start: Vector3::new(k as f64 * 0.5, 0.0, 0.0),
                        seed: k as u64,
                        ..VehicleConfig::default()
                    },
                )
                .map_err(|e| e.to_string())?;
        }
        let mut flights = Vec::new();
        for (k, a) in addrs.iter().enumerate() {
            let link =
                SimConnection::new(world.open(a).map_err(|e| e.to_string())?).into_connection();
            let cf = Crazyflie::connect_from_link(link, NoTocCache)
                .await
                .map_err(|e| e.to_string())?;
            flights.push(tokio::spawn(async move {
                let mut block = cf.log.create_block().await?;
                for v in ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z"] {
                    block.add_variable(v).await?;
                }
                let stream = block.start(LogPeriod::from_millis(10)?).await?;
                cf.high_level_commander
                    .take_off(0.5, None, 1.0, None)
                    .await?;
                tokio::time::sleep(Duration::from_millis(1500)).await;
                let start = tokio::time::Instant::now();
                let x = k as f32 * 0.5;
                while start.elapsed().as_secs_f64() < virtual_s {
                    let _ = stream.next().await?;
                    cf.commander
                        .setpoint_full_state(
                            [x, 0.0, 0.5],
                            [0.0; 3],
                            [0.0; 3],
                            [0.0, 0.0, 0.0, 1.0],
                            [0.0; 3],
                        )
                        .await?;
                }
                cf.disconnect().await;
                Ok::<(), crazyflie_lib::Error>(())
            }));
        }
        let wall = Instant::now();
        for f in flights {
            f.await
                .map_err(|e| e.to_string())?
                .map_err(|e| e.to_string())?;
        }
        Ok(virtual_s / wall.elapsed().as_secs_f64())
    })
}

/// Runs the simulator benchmark.
pub fn sim_bench(budget: Duration) -> Result<SimBench, String> {
    let mut steps = BTreeMap::new();
    for n in SIM_SIZES {
        steps.insert(n, drone_steps_per_s(n, budget).round());
    }
    Ok(SimBench {
        drone_steps_per_s: steps,
        realtime_factor_10_drones_full_stack: (full_stack_factor(10, 10.0)? * 10.0).round() / 10.0,
    })
}

/// p50 and p99 of a set of times.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// The figures of `cfbridge bench loop`.
#[derive(Debug, Clone, Serialize)]
pub struct LoopBench {
    /// Wall-clock processing time of one control tick (latest samples, law, setpoints
    /// queued), µs, by drone count.
    pub tick_us: BTreeMap<usize, Percentiles>,
    /// The same with the flight recorded (every tick, position sample, scene and health
    /// record serialised and written in the loop), µs, by drone count.
    pub tick_us_recording: BTreeMap<usize, Percentiles>,
    /// Seconds to connect 10 simulated drones in real time with the default radio model:
    /// without ("cold") and with ("warm") the TOC cache.
    pub connect_s: BTreeMap<&'static str, f64>,
}

/// A mission of `n` agents on a 1 m grid (beyond each other's d_c), four to a radio, holding
/// their formation for `hold_s` seconds, with the paper's gains and zones.
pub fn grid_mission(n: usize, hold_s: f64) -> String {
    let side = (n as f64).sqrt().ceil() as usize;
    let mut s = format!(
        "[mission]\nname = \"grid{n}\"\n[law]\ngamma = 0.2\ngamma_p = 2.0\ngamma_v = 3.0\ntheta_p = 1.3\ntheta_v = 1.3\nd_r = 0.4\nd_c = 0.7\nmu = 0.5\nlambda = 1e-3\n[graph]\nkind = \"complete\"\n[phases.takeoff]\nheight = 1.0\nduration = 1.0\n[phases.law]\nstart = [0.0, 0.0, 1.0]\nlegs = [{{ until = {hold_s} }}]\n[phases.land]\nduration = 1.0\n"
    );
    for k in 0..n {
        let (x, y) = ((k % side) as f64, (k / side) as f64);
        s.push_str(&format!(
            "[[drone]]\nname = \"d{k}\"\nuri = \"radio://{}/80/2M/E7E7E7{:04X}\"\ninitial_position = [{x}, {y}, 0.0]\noffset = [{x}, {y}, 0.0]\nknows_reference = {}\n",
            k / 4,
            k,
            k == 0
        ));
    }
    s
}

/// Flies `grid_mission(n, hold_s)` on point masses in virtual time (tokio's paused clock),
/// with `opts` (a recorder, tick timing) on top of a 30 s pre-flight timeout.
fn fly_point_mass_grid(
    n: usize,
    hold_s: f64,
    opts: crate::station::flight::FlightOptions,
) -> Result<(), String> {
    use crate::mission::Mission;
    use crate::station::flight::fly;
    use crate::station::transport::Transport;

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .map_err(|e| e.to_string())?;
    rt.block_on(async move {
        let mut m =
            Mission::parse(&grid_mission(n, hold_s), "grid.toml").map_err(|e| e.to_string())?;
        let world = crate::sim_server::simulate(&mut m, cfbridge_sim::vehicle::Model::PointMass, 1)
            .map_err(|e| e.to_string())?;
        let opts = crate::station::flight::FlightOptions {
            preflight_timeout: Duration::from_secs(30),
            ..opts
        };
        fly(&m, std::sync::Arc::new(Transport::new(Some(world))), &opts)
            .await
            .map_err(|e| e.to_string())
            .map(|_| ())
    })
}

fn percentiles(mut v: Vec<f64>) -> Percentiles {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    Percentiles {
        p50: (at(0.5) * 10.0).round() / 10.0,
        p99: (at(0.99) * 10.0).round() / 10.0,
    }
}

/// Runs the control-loop benchmark.
pub fn loop_bench() -> Result<LoopBench, String> {
    use crate::mission::Mission;
    use crate::station::flight::{FlightOptions, connect_only};
    use crate::station::transport::Transport;
    use std::sync::{Arc, Mutex};

    let mut tick_us = BTreeMap::new();
    let mut tick_us_recording = BTreeMap::new();
    for n in [10usize, 50] {
        for recording in [false, true] {
            let times = Arc::new(Mutex::new(Vec::new()));
            let path = std::env::temp_dir().join(format!(
                "cfbridge-bench-loop-{}-{n}.mcap",
                std::process::id()
            ));
            let recorder = if recording {
                let r = crate::record::Recorder::create(&path, crate::record::Flush::LogTime)
                    .map_err(|e| e.to_string())?;
                Some(Arc::new(Mutex::new(r)))
            } else {
                None
            };
            let opts = FlightOptions {
                tick_times: Some(times.clone()),
                recorder: recorder.clone(),
                ..FlightOptions::default()
            };
            fly_point_mass_grid(n, 3.0, opts)?;
            if let Some(r) = recorder {
                r.lock()
                    .map_err(|e| e.to_string())?
                    .finish()
                    .map_err(|e| e.to_string())?;
                let _ = std::fs::remove_file(&path);
            }
            let v = times.lock().map_err(|e| e.to_string())?.clone();
            if recording {
                tick_us_recording.insert(n, percentiles(v));
            } else {
                tick_us.insert(n, percentiles(v));
            }
        }
    }

    let mut connect_s = BTreeMap::new();
    let cache = std::env::temp_dir().join(format!("cfbridge-bench-toc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&cache);
    for label in ["cold", "warm"] {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?;
        let cache = cache.clone();
        let secs = rt.block_on(async move {
            let mut text = grid_mission(10, 1.0);
            // All ten on one radio, as a small swarm flies.
            for k in 0..10 {
                text = text.replace(
                    &format!("radio://{}/80/2M/E7E7E7{k:04X}", k / 4),
                    &format!("radio://0/80/2M/E7E7E7{k:04X}"),
                );
            }
            let mut m = Mission::parse(&text, "grid.toml").map_err(|e| e.to_string())?;
            let world =
                crate::sim_server::simulate(&mut m, cfbridge_sim::vehicle::Model::PointMass, 1)
                    .map_err(|e| e.to_string())?;
            let opts = FlightOptions {
                toc_cache: Some(cache),
                connect_timeout: Duration::from_secs(60),
                ..FlightOptions::default()
            };
            let (_, took) = connect_only(&m, Arc::new(Transport::new(Some(world))), &opts)
                .await
                .map_err(|e| e.to_string())?;
            Ok::<f64, String>(took.as_secs_f64())
        })?;
        connect_s.insert(label, (secs * 1000.0).round() / 1000.0);
    }
    let _ = std::fs::remove_dir_all(&cache);
    Ok(LoopBench {
        tick_us,
        tick_us_recording,
        connect_s,
    })
}

/// Replay and report speed on a recorded flight.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayBench {
    /// Agents in the recorded flight.
    pub drones: usize,
    /// Law-phase time of the recorded flight, s.
    pub flight_s: f64,
    /// Wall time of `cfbridge replay` on it, s.
    pub replay_s: f64,
    /// Flight time over replay time (target: at least 100).
    pub replay_speedup: f64,
    /// Wall time of `cfbridge report --no-figures` on it: read, decode, metrics, s.
    pub report_s: f64,
    /// Wall time of the whole `cfbridge report` with its figures (PNG and SVG), s
    /// (target: under 2).
    pub report_with_figures_s: f64,
}

/// Records a point-mass flight of `drones` agents holding a grid for `hold_s` s, then times
/// replay and report on the file (kept at `keep`, else deleted).
pub fn replay_bench(
    drones: usize,
    hold_s: f64,
    keep: Option<&std::path::Path>,
) -> Result<ReplayBench, String> {
    use std::sync::{Arc, Mutex};

    let path = keep.map(std::path::Path::to_path_buf).unwrap_or_else(|| {
        std::env::temp_dir().join(format!(
            "cfbridge-bench-replay-{}-{drones}.mcap",
            std::process::id()
        ))
    });
    let recorder = crate::record::Recorder::create(&path, crate::record::Flush::LogTime)
        .map_err(|e| e.to_string())?;
    let recorder = Arc::new(Mutex::new(recorder));
    let opts = crate::station::flight::FlightOptions {
        recorder: Some(recorder.clone()),
        ..Default::default()
    };
    fly_point_mass_grid(drones, hold_s, opts)?;
    recorder
        .lock()
        .map_err(|e| e.to_string())?
        .finish()
        .map_err(|e| e.to_string())?;
    let wall = Instant::now();
    let outcome = crate::replay::replay(&path).map_err(|e| e.to_string())?;
    let replay_s = wall.elapsed().as_secs_f64();
    if let Some((tick, ..)) = outcome.mismatch {
        return Err(format!("the replay differs at tick {tick}"));
    }
    let wall = Instant::now();
    let report = crate::report::report(&path).map_err(|e| e.to_string())?;
    let report_s = wall.elapsed().as_secs_f64();
    let figures = {
        let mut name = path.file_stem().unwrap_or_default().to_os_string();
        name.push("-report");
        path.with_file_name(name)
    };
    let wall = Instant::now();
    let log = crate::flight_log::FlightLog::load(&path).map_err(|e| e.to_string())?;
    std::hint::black_box(crate::report::report_of(&log));
    crate::figures::write_figures(
        &log,
        &figures,
        &crate::figures::default_snapshot_times(&log),
    )
    .map_err(|e| e.to_string())?;
    let report_with_figures_s = wall.elapsed().as_secs_f64();
    if keep.is_none() {
        let _ = std::fs::remove_file(&path);
        let _ = std::fs::remove_dir_all(&figures);
    }
    Ok(ReplayBench {
        drones,
        flight_s: report.duration_s,
        replay_s,
        replay_speedup: report.duration_s / replay_s,
        report_s,
        report_with_figures_s,
    })
}

/// The figures of `cfbridge bench filter`.
#[derive(Debug, Clone, Serialize)]
pub struct FilterBench {
    /// Microseconds per centralised filter step on crossing scenes, by agent count.
    pub filter_step_us: BTreeMap<usize, Percentiles>,
    /// Scenes timed per agent count.
    pub scenes: usize,
}

/// Runs of each scene in `cfbridge bench filter`, of which the fastest counts. (On this
/// shared 2-core machine, the best of three still carried the neighbours' work: its p50 at
/// 50 agents came out 50 % above the best of seven, run for run.)
pub const FILTER_RUNS: usize = 7;

/// Agent counts of `cfbridge bench filter`.
pub const FILTER_SIZES: [usize; 4] = [4, 10, 50, 100];

/// `n` points evenly on a circle of `radius` about (0, 0, 1), and for each the point
/// opposite: the starts and spots of an antipodal swap.
pub fn antipodal_circle(n: usize, radius: f64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let at = |k: f64| {
        let a = std::f64::consts::TAU * k / n as f64;
        Vector3::new(radius * a.cos(), radius * a.sin(), 1.0)
    };
    let starts = (0..n).map(|k| at(k as f64)).collect();
    let goals = (0..n).map(|k| at(k as f64 + n as f64 / 2.0)).collect();
    (starts, goals)
}

/// One crossing scene: the agents' states, the law's commands, the agents' spots.
pub type CrossingScene = (Vec<DroneState>, Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// The crossing scenes of `n` agents: on a circle (0.5 m apart, at least 1 m across), each
/// driven to the antipodal spot by a PD law through the centralised filter; every tick of
/// the first `seconds` is one scene (states and the law's commands).
pub fn crossing_scenes(n: usize, seconds: f64) -> Vec<CrossingScene> {
    use crate::separation::{Filter, Outcome, Scene, Separation};
    let radius = (n as f64 * 0.5 / std::f64::consts::TAU).max(1.0);
    let (starts, goals) = antipodal_circle(n, radius);
    let mut states: Vec<DroneState> = starts
        .iter()
        .map(|p| DroneState {
            p: *p,
            v: Vector3::zeros(),
        })
        .collect();
    let controlled = vec![true; n];
    let mut filter = Filter::new(Separation::default());
    let mut out = Outcome::default();
    let dt = 0.01;
    let mut scenes = Vec::new();
    for _ in 0..(seconds / dt) as usize {
        let u_law: Vec<Vector3<f64>> = states
            .iter()
            .zip(&goals)
            .map(|(s, g)| ((g - s.p) * 2.0 - s.v * 3.0).cap_magnitude(4.0))
            .collect();
        scenes.push((states.clone(), u_law.clone(), goals.clone()));
        filter.apply(
            &Scene::agents_only(&states, &controlled, &u_law, &goals),
            &mut out,
        );
        for (s, u) in states.iter_mut().zip(&out.u) {
            s.p += s.v * dt + u * (0.5 * dt * dt);
            s.v += u * dt;
        }
    }
    scenes
}

/// Times the centralised filter on every crossing scene of 10 s, for each size.
pub fn filter_bench(sizes: &[usize]) -> FilterBench {
    use crate::separation::{Filter, Outcome, Scene, Separation};
    let mut out = FilterBench {
        filter_step_us: BTreeMap::new(),
        scenes: 0,
    };
    for &n in sizes {
        let scenes = crossing_scenes(n, 10.0);
        out.scenes = scenes.len();
        let controlled = vec![true; n];
        let mut filter = Filter::new(Separation::default());
        let mut result = Outcome::default();
        let times: Vec<f64> = scenes
            .iter()
            .map(|(states, u_law, goals)| {
                let scene = Scene::agents_only(states, &controlled, u_law, goals);
                // The best of several runs of the same scene: the scene's cost, not the
                // machine's other work.
                (0..FILTER_RUNS)
                    .map(|_| {
                        let t = Instant::now();
                        filter.apply(&scene, &mut result);
                        t.elapsed().as_secs_f64() * 1e6
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        out.filter_step_us.insert(n, percentiles(times));
    }
    out
}
