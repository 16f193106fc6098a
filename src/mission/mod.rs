//! Mission files: what to fly, with which law, in which phases.
//!
//! [`Mission::load`] reads a TOML file (see `config/paper.toml` for every key, commented) and
//! validates it completely: every problem is reported with the file, line, column and key.
//! A loaded mission always has a connected graph and at least one drone that knows the
//! reference; whether its gains satisfy Theorem 1 is [`crate::theorem`]'s business, and
//! whether its formation leaves room for the separation filter is [`closest_spots`]'.

mod error;
mod file;
mod spots;
mod validate;

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use cfbridge_sim::link::DongleKind;
use nalgebra::Vector3;

pub use error::{MissionError, Problem, line_col};
pub use spots::{SPOT_STEP, closest_spots};
pub use validate::{MAX_SEPARATION_LATENCY, MAX_Z_SCALE};

use crate::law::{FormationLaw, Zones};
use crate::separation::{FilterMode, Separation};
use crate::uri::LinkUri;

/// One agent of the formation.
#[derive(Debug, Clone, PartialEq)]
pub struct Drone {
    /// Unique name.
    pub name: String,
    /// How to reach it.
    pub uri: LinkUri,
    /// Where it stands before take-off, m.
    pub initial_position: Vector3<f64>,
    /// Nominal formation offset, m.
    pub offset: Vector3<f64>,
    /// delta_i.
    pub knows_reference: bool,
    /// The zones it applies to other objects (pair overrides aside).
    pub zones: Zones,
}

/// What kind of object an obstacle is.
#[derive(Debug, Clone, PartialEq)]
pub enum ObstacleKind {
    /// A Crazyflie whose position comes from the positioning system like any drone's.
    Drone {
        /// How to reach it.
        uri: LinkUri,
        /// Where it stands before take-off, m.
        initial_position: Vector3<f64>,
        /// Whether cfbridge takes it off and hovers it (else it only tracks it).
        fly: bool,
    },
    /// A fixed point.
    Fixed {
        /// Where it is, m.
        position: Vector3<f64>,
    },
}

/// An object the agents avoid; it takes no part in the consensus.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// Unique name.
    pub name: String,
    /// What it is.
    pub kind: ObstacleKind,
}

impl Obstacle {
    /// Where it is before the flight starts.
    pub fn initial_position(&self) -> Vector3<f64> {
        match &self.kind {
            ObstacleKind::Drone {
                initial_position, ..
            } => *initial_position,
            ObstacleKind::Fixed { position } => *position,
        }
    }
}

/// One Crazyflie of a mission, agent or obstacle.
#[derive(Debug, Clone, PartialEq)]
pub struct Crazyflie {
    /// Index in the law's object order (drones, then obstacles).
    pub object: usize,
    /// Name.
    pub name: String,
    /// Link.
    pub uri: LinkUri,
    /// Where it stands before take-off.
    pub initial_position: Vector3<f64>,
    /// An agent of the formation (else an obstacle).
    pub agent: bool,
    /// Taken off, hovered and landed by cfbridge (else only tracked).
    pub flown: bool,
}

/// How the graph was given (for display; the law holds the graph itself).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraphKind {
    /// Every pair.
    Complete,
    /// i with i +- 1.
    Ring,
    /// Listed edges.
    Explicit,
}

/// The take-off phase: all flying drones rise by `height` in `duration` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Takeoff {
    /// Height above the start, m.
    pub height: f64,
    /// Seconds.
    pub duration: f64,
}

/// The landing phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Land {
    /// Seconds.
    pub duration: f64,
}

/// What to do when a drone leaves the geofence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BreachAction {
    /// That drone lands; the others go on.
    LandDrone,
    /// Everyone lands.
    LandAll,
}

/// What to do when a drone's link is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkLostAction {
    /// The others go on, with its last position as an obstacle.
    Obstacle,
    /// Everyone lands.
    LandAll,
}

/// The safety rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Safety {
    /// The allowed box (lowest, highest corner), if any.
    pub geofence: Option<(Vector3<f64>, Vector3<f64>)>,
    /// Geofence breach.
    pub on_breach: BreachAction,
    /// Oldest sample the law uses, s; an older one makes that drone hold and land.
    pub max_sample_age: f64,
    /// Largest Kalman position variance in flight, m^2 (any axis); a larger one (the
    /// positioning system lost the drone: its estimate drifts on the IMU alone) lands it.
    pub max_variance: f64,
    /// Battery voltage that lands a drone in flight, V (below it for a second; the
    /// firmware's own low-battery level on a Crazyflie 2.x is 3.2 V, and it never lands by
    /// itself).
    pub land_battery: f64,
    /// Link loss (and a supervisor that locks a drone).
    pub on_link_lost: LinkLostAction,
    /// Emergency-stop watchdog keepalive.
    pub estop_keepalive: bool,
}

impl Default for Safety {
    fn default() -> Self {
        Safety {
            geofence: None,
            on_breach: BreachAction::LandDrone,
            max_sample_age: 0.25,
            max_variance: MAX_FLIGHT_VARIANCE,
            land_battery: 3.2,
            on_link_lost: LinkLostAction::Obstacle,
            estop_keepalive: false,
        }
    }
}

/// The default `safety.max_variance`, m^2: a 3 cm standard deviation, the pre-flight limit. A
/// Lighthouse or motion-capture fix keeps it near 1e-5; without one the firmware's Kalman
/// filter grows it by `q^2 dt t^3 / 3` (its acceleration process noise q, 0.5 m/s^2
/// horizontally and 1.0 vertically, added every 1 ms pass): the vertical one crosses it about
/// 1.4 s after the fix is lost, when an estimate drifting at 0.15 m/s^2 is 16 cm off.
pub const MAX_FLIGHT_VARIANCE: f64 = 1e-3;

/// What to do when a Crazyflie does not connect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnMissing {
    /// Do not fly.
    #[default]
    Abort,
    /// Fly the others; a missing agent stays where it stands, as an obstacle.
    FlyWithout,
}

/// How the ground station flies the mission.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Station {
    /// The output mode ("full-state", "velocity", "attitude"); None: the default.
    pub output: Option<String>,
    /// Missing Crazyflies.
    pub on_missing: OnMissing,
    /// Seconds a connecting Crazyflie may stay silent (None: the command line's).
    pub connect_timeout: Option<f64>,
    /// Lowest battery to take off with, V (None: the default).
    pub min_battery: Option<f64>,
    /// Firmware parameters for every Crazyflie, in name order.
    pub params: Vec<(String, f64)>,
}

/// The Crazyradio dongles (`[radio]`): what kind each is, which sets what a transaction costs
/// (see [`cfbridge_sim::link::radio`], the model both the budget check and the simulator run).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Radios {
    /// The kind of every dongle not named in `dongles`.
    pub kind: DongleKind,
    /// Dongles of another kind, by index.
    pub dongles: BTreeMap<u8, DongleKind>,
}

impl Radios {
    /// The kind of dongle `index`.
    pub fn kind_of(&self, index: u8) -> DongleKind {
        self.dongles.get(&index).copied().unwrap_or(self.kind)
    }
}

/// A validated mission.
#[derive(Debug, Clone)]
pub struct Mission {
    /// The file it came from.
    pub path: PathBuf,
    /// The file's text, as read (recordings keep it).
    pub text: String,
    /// Short name.
    pub name: String,
    /// Free text.
    pub description: Option<String>,
    /// The agents, in file order (the law's drone order).
    pub drones: Vec<Drone>,
    /// The obstacles, in file order (the law's obstacle order).
    pub obstacles: Vec<Obstacle>,
    /// How the graph was given.
    pub graph_kind: GraphKind,
    /// The law, ready to run.
    pub law: FormationLaw,
    /// Law ticks per second.
    pub rate_hz: f64,
    /// Take-off.
    pub takeoff: Takeoff,
    /// Landing.
    pub land: Land,
    /// Safety rules.
    pub safety: Safety,
    /// How the ground station flies it.
    pub station: Station,
    /// The separation filter (`[separation]`; the defaults when the table is absent).
    pub separation: Separation,
    /// The dongles.
    pub radios: Radios,
}

impl Mission {
    /// Reads and validates the mission file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Mission, MissionError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| MissionError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Validates mission text; `path` names it in errors and gives the default name.
    pub fn parse(text: &str, path: impl AsRef<Path>) -> Result<Mission, MissionError> {
        validate::parse(text, path.as_ref())
    }

    /// Names of every object, drones first, then obstacles (the law's object order).
    pub fn object_names(&self) -> Vec<String> {
        self.drones
            .iter()
            .map(|d| d.name.clone())
            .chain(self.obstacles.iter().map(|o| o.name.clone()))
            .collect()
    }

    /// Where every object stands before the flight, drones first, then obstacles.
    pub fn initial_positions(&self) -> Vec<Vector3<f64>> {
        self.drones
            .iter()
            .map(|d| d.initial_position)
            .chain(self.obstacles.iter().map(Obstacle::initial_position))
            .collect()
    }

    /// Where every object is when the law phase starts: flown Crazyflies risen by the take-off
    /// height, fixed and tracked-only obstacles where they are (drones first, then obstacles).
    pub fn law_start_positions(&self) -> Vec<Vector3<f64>> {
        let up = Vector3::new(0.0, 0.0, self.takeoff.height);
        self.drones
            .iter()
            .map(|d| d.initial_position + up)
            .chain(self.obstacles.iter().map(|o| match &o.kind {
                ObstacleKind::Drone {
                    initial_position,
                    fly: true,
                    ..
                } => initial_position + up,
                _ => o.initial_position(),
            }))
            .collect()
    }

    /// Every Crazyflie of the mission, agents first, then obstacle drones, each with its
    /// index in the law's object order.
    pub fn crazyflies(&self) -> Vec<Crazyflie> {
        let n = self.drones.len();
        self.drones
            .iter()
            .enumerate()
            .map(|(k, d)| Crazyflie {
                object: k,
                name: d.name.clone(),
                uri: d.uri.clone(),
                initial_position: d.initial_position,
                agent: true,
                flown: true,
            })
            .chain(
                self.obstacles
                    .iter()
                    .enumerate()
                    .filter_map(|(k, o)| match &o.kind {
                        ObstacleKind::Drone {
                            uri,
                            initial_position,
                            fly,
                        } => Some(Crazyflie {
                            object: n + k,
                            name: o.name.clone(),
                            uri: uri.clone(),
                            initial_position: *initial_position,
                            agent: false,
                            flown: *fly,
                        }),
                        ObstacleKind::Fixed { .. } => None,
                    }),
            )
            .collect()
    }

    /// Points object `object` (the law's order) at another link.
    pub fn set_uri(&mut self, object: usize, uri: LinkUri) {
        let n = self.drones.len();
        if object < n {
            self.drones[object].uri = uri;
        } else if let Some(Obstacle {
            kind: ObstacleKind::Drone { uri: u, .. },
            ..
        }) = self.obstacles.get_mut(object - n)
        {
            *u = uri;
        }
    }

    /// Seconds from the start of take-off to the end of landing.
    pub fn duration(&self) -> f64 {
        self.takeoff.duration + self.law.reference().duration() + self.land.duration
    }
}

fn v3(v: &Vector3<f64>) -> String {
    format!("({:.3}, {:.3}, {:.3})", v.x, v.y, v.z)
}

impl fmt::Display for Mission {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "mission `{}` ({})", self.name, self.path.display())?;
        if let Some(d) = &self.description {
            writeln!(f, "  {}", d.trim())?;
        }
        let g = self.law.gains();
        writeln!(
            f,
            "law: gamma {}, gamma_p {}, gamma_v {}, theta_p {}, theta_v {}; {} Hz",
            g.gamma, g.gamma_p, g.gamma_v, g.theta_p, g.theta_v, self.rate_hz
        )?;
        let kind = match self.graph_kind {
            GraphKind::Complete => "complete",
            GraphKind::Ring => "ring",
            GraphKind::Explicit => "explicit",
        };
        writeln!(
            f,
            "graph: {kind}, {} edge(s); shape: {}",
            self.law.graph().edge_count(),
            self.law.shape()
        )?;
        writeln!(f, "drones:")?;
        for d in &self.drones {
            let z = d.zones;
            writeln!(
                f,
                "  {:<8} {:<30} start {}  offset {}  delta {}  d_r {} d_c {} mu {} lambda {}",
                d.name,
                d.uri.to_string(),
                v3(&d.initial_position),
                v3(&d.offset),
                u8::from(d.knows_reference),
                z.d_r,
                z.d_c,
                z.mu,
                z.lambda
            )?;
        }
        if !self.obstacles.is_empty() {
            writeln!(f, "obstacles:")?;
        }
        for o in &self.obstacles {
            match &o.kind {
                ObstacleKind::Drone {
                    uri,
                    initial_position,
                    fly,
                } => writeln!(
                    f,
                    "  {:<8} {:<30} start {}  {}",
                    o.name,
                    uri.to_string(),
                    v3(initial_position),
                    if *fly {
                        "flown (hovers)"
                    } else {
                        "tracked only"
                    }
                )?,
                ObstacleKind::Fixed { position } => {
                    writeln!(f, "  {:<8} fixed at {}", o.name, v3(position))?
                }
            }
        }
        writeln!(
            f,
            "phases: take-off {} m in {} s; law {} s; land in {} s ({} s in all)",
            self.takeoff.height,
            self.takeoff.duration,
            self.law.reference().duration(),
            self.land.duration,
            self.duration()
        )?;
        let r = self.law.reference();
        write!(f, "reference: start {}", v3(&r.start()))?;
        for (t0, t1, v) in r.legs() {
            if v.norm() == 0.0 {
                write!(f, "; hold {t0}-{t1} s")?;
            } else {
                write!(f, "; {t0}-{t1} s at {} m/s", v3(&v))?;
            }
        }
        writeln!(f)?;
        let s = &self.separation;
        if s.mode == FilterMode::Off {
            writeln!(f, "separation: off (the paper's law alone)")
        } else {
            let speed = s.max_speed.map_or_else(
                || "no speed limit".to_string(),
                |v| format!("max_speed {v} m/s"),
            );
            writeln!(
                f,
                "separation: {} filter, min_distance {} m + margin {} m, max_acceleration {} m/s^2, {speed}, latency {} s, z_scale {}",
                s.mode.name(),
                s.min_distance,
                s.margin,
                s.max_acceleration,
                s.latency,
                s.z_scale
            )
        }
    }
}

#[cfg(test)]
mod tests;
