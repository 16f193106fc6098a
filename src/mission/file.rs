//! The mission file as written: serde structs that mirror the TOML one to one.
//!
//! Every table refuses unknown keys, and every value a later check may complain about is kept
//! with its place in the file (`Spanned`), so that an error can name the line. Turning this into
//! a [`super::Mission`] (and every check beyond types) happens in `super::validate`.

use serde::Deserialize;
use serde::de::{self, SeqAccess, Visitor};
use toml::Spanned;

/// Three numbers, exactly: `[x, y, z]`. (serde's `[f64; 3]` would silently drop a fourth.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vec3(pub [f64; 3]);

impl<'de> Deserialize<'de> for Vec3 {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Vec3;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("an array of three numbers [x, y, z]")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec3, A::Error> {
                let mut out = [0.0; 3];
                for (k, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(k, &self))?;
                }
                let mut extra = 0;
                while seq.next_element::<de::IgnoredAny>()?.is_some() {
                    extra += 1;
                }
                if extra > 0 {
                    return Err(de::Error::invalid_length(3 + extra, &self));
                }
                Ok(Vec3(out))
            }
        }
        d.deserialize_seq(V)
    }
}

/// The whole file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    /// `[mission]`: name and description.
    #[serde(default)]
    pub mission: Option<MissionMeta>,
    /// `[law]`: gains and default zones.
    pub law: Spanned<LawTable>,
    /// `[graph]`: the communication graph.
    pub graph: Spanned<GraphTable>,
    /// `[formation]`: the shape family.
    #[serde(default)]
    pub formation: Option<Spanned<FormationTable>>,
    /// `[phases]`: take-off, law phase, landing.
    pub phases: PhasesTable,
    /// `[station]`: how the ground station flies.
    #[serde(default)]
    pub station: Option<Spanned<StationTable>>,
    /// `[safety]`: what to do when something goes wrong.
    #[serde(default)]
    pub safety: Option<Spanned<SafetyTable>>,
    /// `[separation]`: the separation filter.
    #[serde(default)]
    pub separation: Option<Spanned<SeparationTable>>,
    /// `[radio]`: the Crazyradio dongles.
    #[serde(default)]
    pub radio: Option<Spanned<RadioTable>>,
    /// `[[drone]]`: the agents, in order.
    #[serde(default)]
    pub drone: Vec<Spanned<DroneTable>>,
    /// `[[obstacle]]`: other objects the agents must avoid.
    #[serde(default)]
    pub obstacle: Vec<Spanned<ObstacleTable>>,
}

/// `[mission]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionMeta {
    /// Short name, used in file names of recordings.
    pub name: Option<Spanned<String>>,
    /// Free text.
    pub description: Option<String>,
}

/// `[law]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawTable {
    /// Theorem 1's gamma.
    pub gamma: Spanned<f64>,
    /// Position gain.
    pub gamma_p: Spanned<f64>,
    /// Velocity gain.
    pub gamma_v: Spanned<f64>,
    /// Theorem 1's theta_p.
    pub theta_p: Spanned<f64>,
    /// Theorem 1's theta_v.
    pub theta_v: Spanned<f64>,
    /// Default risky radius of every drone, m.
    pub d_r: Spanned<f64>,
    /// Default cautionary radius of every drone, m.
    pub d_c: Spanned<f64>,
    /// Default mu of every pair.
    pub mu: Spanned<f64>,
    /// Default lambda of every pair.
    pub lambda: Spanned<f64>,
    /// `[[law.pair]]`: per-pair overrides.
    #[serde(default)]
    pub pair: Vec<Spanned<PairTable>>,
}

/// `[[law.pair]]`: zones for one pair of objects, overriding the drones' own.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairTable {
    /// The two objects (drone or obstacle names; at least one a drone).
    pub between: Spanned<Vec<Spanned<String>>>,
    /// Risky radius, m.
    pub d_r: Option<Spanned<f64>>,
    /// Cautionary radius, m.
    pub d_c: Option<Spanned<f64>>,
    /// Potential maximum.
    pub mu: Option<Spanned<f64>>,
    /// Potential value beyond d_c.
    pub lambda: Option<Spanned<f64>>,
}

/// `[graph]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphTable {
    /// "complete", "ring" or "explicit".
    pub kind: Spanned<String>,
    /// Weight of every edge for "complete" and "ring" (default 1).
    pub weight: Option<Spanned<f64>>,
    /// `[[graph.edge]]` for "explicit".
    #[serde(default)]
    pub edge: Vec<Spanned<EdgeTable>>,
}

/// `[[graph.edge]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeTable {
    /// The two drones.
    pub between: Spanned<Vec<Spanned<String>>>,
    /// a_ij (default 1).
    pub weight: Option<Spanned<f64>>,
}

/// `[formation]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationTable {
    /// "constant", "rotating" or "scaling".
    pub shape: Spanned<String>,
    /// rotating: degrees per second.
    pub rate_deg_s: Option<Spanned<f64>>,
    /// rotating: axis (default +z).
    pub axis: Option<Spanned<Vec3>>,
    /// scaling: relative amplitude.
    pub amplitude: Option<Spanned<f64>>,
    /// scaling: period, s.
    pub period_s: Option<Spanned<f64>>,
}

/// `[station]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationTable {
    /// "full-state", "velocity" or "attitude".
    pub output: Option<Spanned<String>>,
    /// "abort" or "fly-without".
    pub on_missing: Option<Spanned<String>>,
    /// Seconds allowed to connect each Crazyflie.
    pub connect_timeout: Option<Spanned<f64>>,
    /// Lowest battery voltage to take off with, V.
    pub min_battery: Option<Spanned<f64>>,
    /// Firmware parameters set on every Crazyflie before take-off (name = number).
    #[serde(default)]
    pub params: std::collections::BTreeMap<String, Spanned<f64>>,
}

/// `[safety]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyTable {
    /// Lowest corner of the allowed box, m.
    pub geofence_min: Option<Spanned<Vec3>>,
    /// Highest corner of the allowed box, m.
    pub geofence_max: Option<Spanned<Vec3>>,
    /// "land-drone" or "land-all".
    pub on_breach: Option<Spanned<String>>,
    /// Oldest position sample the law may use, s.
    pub max_sample_age: Option<Spanned<f64>>,
    /// Largest Kalman position variance in flight, m^2.
    pub max_variance: Option<Spanned<f64>>,
    /// Battery voltage that lands a drone in flight (below it for a second), V.
    pub land_battery: Option<Spanned<f64>>,
    /// "obstacle" (the others go on, its last position an obstacle) or "land-all".
    pub on_link_lost: Option<Spanned<String>>,
    /// Send the supervisor's emergency-stop watchdog keepalive (the drones stop themselves
    /// when the ground station goes silent for a second).
    pub estop_keepalive: Option<bool>,
}

/// `[separation]` (every key optional; absent keys take
/// [`crate::separation::Separation::default`]'s values).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeparationTable {
    /// "centralised", "decentralised" or "off".
    pub mode: Option<Spanned<String>>,
    /// Smallest allowed distance between two objects, centre to centre, m.
    pub min_distance: Option<Spanned<f64>>,
    /// The acceleration each agent is counted on to brake with, m/s^2.
    pub max_acceleration: Option<Spanned<f64>>,
    /// Largest speed of an agent, m/s.
    pub max_speed: Option<Spanned<f64>>,
    /// How far ahead every state is predicted before filtering, s.
    pub latency: Option<Spanned<f64>>,
    /// Vertical distances count divided by this.
    pub z_scale: Option<Spanned<f64>>,
    /// Added to `min_distance` inside the filter, m.
    pub margin: Option<Spanned<f64>>,
}

/// `[radio]` (every key optional).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioTable {
    /// The kind of every dongle: "2.0", "2.0-legacy" or "pa".
    pub kind: Option<Spanned<String>>,
    /// Dongles of another kind, by index (`dongle = { 1 = "pa" }`).
    pub dongle: Option<std::collections::BTreeMap<String, Spanned<String>>>,
}

/// `[phases]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhasesTable {
    /// `[phases.takeoff]`.
    pub takeoff: Spanned<TakeoffTable>,
    /// `[phases.law]`.
    pub law: Spanned<LawPhaseTable>,
    /// `[phases.land]`.
    pub land: Spanned<LandTable>,
}

/// `[phases.takeoff]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TakeoffTable {
    /// Height above the start, m.
    pub height: Spanned<f64>,
    /// Seconds.
    pub duration: Spanned<f64>,
}

/// `[phases.law]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawPhaseTable {
    /// Control ticks per second (default 100).
    pub rate_hz: Option<Spanned<f64>>,
    /// r(0), m.
    pub start: Spanned<Vec3>,
    /// The reference's legs, in order.
    pub legs: Spanned<Vec<Spanned<LegTable>>>,
}

/// One leg of `[phases.law] legs`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegTable {
    /// End point; absent for a hold.
    pub to: Option<Vec3>,
    /// Law-phase time at which the leg ends, s.
    pub until: f64,
}

/// `[phases.land]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandTable {
    /// Seconds.
    pub duration: Spanned<f64>,
}

/// `[[drone]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DroneTable {
    /// Unique name.
    pub name: Spanned<String>,
    /// Link URI: radio://, sim:// or udp://.
    pub uri: Spanned<String>,
    /// Where it stands before take-off, m.
    pub initial_position: Spanned<Vec3>,
    /// Its nominal offset in the formation, m.
    pub offset: Spanned<Vec3>,
    /// delta_i: whether it knows r(t) (default false).
    #[serde(default)]
    pub knows_reference: bool,
    // Its own zones, overriding `[law]`'s:
    /// Risky radius, m.
    pub d_r: Option<Spanned<f64>>,
    /// Cautionary radius, m.
    pub d_c: Option<Spanned<f64>>,
    /// Potential maximum.
    pub mu: Option<Spanned<f64>>,
    /// Potential value beyond d_c.
    pub lambda: Option<Spanned<f64>>,
}

/// `[[obstacle]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleTable {
    /// Unique name.
    pub name: Spanned<String>,
    /// "drone" (a Crazyflie whose position comes from the positioning system) or "fixed".
    pub kind: Spanned<String>,
    /// drone: link URI.
    pub uri: Option<Spanned<String>>,
    /// drone: where it stands before take-off, m.
    pub initial_position: Option<Spanned<Vec3>>,
    /// drone: whether cfbridge takes it off and hovers it (default true) or only tracks it.
    pub fly: Option<bool>,
    /// fixed: where it is, m.
    pub position: Option<Spanned<Vec3>>,
}
