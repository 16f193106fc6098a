//! What the firmware knows at one tick, and the log variables that read it: the stock
//! firmware's log TOC (names, types, units; see [`super::stock_toc`]), the modelled ones reading
//! the telemetry.

use std::sync::LazyLock;

use nalgebra::Vector3;

use super::stock_toc;
use super::toc::{self, Entry};
use super::value::{Kind, Value};
use crate::crtp::quaternion;

/// Everything a log variable can read.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Telemetry {
    /// Estimated position, m (world).
    pub p: Vector3<f64>,
    /// Estimated velocity, m/s.
    pub v: Vector3<f64>,
    /// Estimated acceleration without gravity, in G (world).
    pub a_g: Vector3<f64>,
    /// Roll, pitch, yaw in degrees, right-hand about x, y, z.
    pub rpy_deg: Vector3<f64>,
    /// Attitude quaternion x, y, z, w.
    pub q: [f64; 4],
    /// Body rates about x, y, z, deg/s.
    pub rates_deg: Vector3<f64>,
    /// Battery voltage, V.
    pub vbat: f64,
    /// pm.state: 0 battery, 1 charging, 2 charged, 3 low power, 4 shutdown.
    pub pm_state: i8,
    /// Battery level, percent.
    pub battery_level: u8,
    /// supervisor.info bitfield.
    pub supervisor_info: u16,
    /// Kalman position variances x, y, z.
    pub var_pos: Vector3<f64>,
    /// Kalman velocity variance.
    pub var_vel: f64,
    /// Kalman attitude-error variance.
    pub var_att: f64,
    /// Last external position received, m.
    pub loc_srv: Vector3<f64>,
    /// Tick (ms, low 16 bits) of the last external position.
    pub loc_srv_tick: u16,
    /// Radio RSSI, -dBm.
    pub rssi: u8,
    /// Controller target position, velocity, acceleration.
    pub target: [Vector3<f64>; 3],
    /// Attitude setpoint (firmware convention) and thrust.
    pub stabilizer: [f64; 4],
    /// Motor commands.
    pub motors: [u16; 4],
}

/// A log variable: where it lives in the TOC and how it reads the telemetry.
#[derive(Clone, Copy)]
pub struct LogVar {
    /// Group.
    pub group: &'static str,
    /// Name.
    pub name: &'static str,
    /// Storage type.
    pub kind: Kind,
    /// In the core set.
    pub core: bool,
    /// Reads the value.
    pub read: fn(&Telemetry) -> f64,
}

impl std::fmt::Debug for LogVar {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}", self.group, self.name)
    }
}

impl LogVar {
    /// The value now, in its storage type.
    pub fn value(&self, t: &Telemetry) -> Value {
        Value::from_f64(self.kind, (self.read)(t))
    }
}

/// How the simulator reads one stock log variable.
struct Read {
    group: &'static str,
    name: &'static str,
    read: fn(&Telemetry) -> f64,
}

macro_rules! reads {
    ($( $group:literal { $( $name:literal => $read:expr );* $(;)? } )*) => {
        &[ $( $( Read { group: $group, name: $name, read: $read }, )* )* ]
    };
}

fn mm(x: f64) -> f64 {
    (x * 1000.0).clamp(-32768.0, 32767.0)
}

/// The variables the simulator models, with the firmware's units; every other stock variable
/// reads 0. Types and the core flag come from the stock table.
static MODELLED: &[Read] = reads! {
    "stateEstimate" {
        "x" => |t| t.p.x;
        "y" => |t| t.p.y;
        "z" => |t| t.p.z;
        "vx" => |t| t.v.x;
        "vy" => |t| t.v.y;
        "vz" => |t| t.v.z;
        "ax" => |t| t.a_g.x;
        "ay" => |t| t.a_g.y;
        "az" => |t| t.a_g.z;
        "roll" => |t| t.rpy_deg.x;
        // The firmware logs pitch in its legacy convention: nose up positive.
        "pitch" => |t| -t.rpy_deg.y;
        "yaw" => |t| t.rpy_deg.z;
        "qx" => |t| t.q[0];
        "qy" => |t| t.q[1];
        "qz" => |t| t.q[2];
        "qw" => |t| t.q[3];
    }
    "stateEstimateZ" {
        "x" => |t| mm(t.p.x);
        "y" => |t| mm(t.p.y);
        "z" => |t| mm(t.p.z);
        "vx" => |t| mm(t.v.x);
        "vy" => |t| mm(t.v.y);
        "vz" => |t| mm(t.v.z);
        "ax" => |t| mm(t.a_g.x * 9.81);
        "ay" => |t| mm(t.a_g.y * 9.81);
        "az" => |t| mm((t.a_g.z + 1.0) * 9.81);
        "quat" => |t| quaternion::compress(t.q.map(|v| v as f32)) as f64;
        "rateRoll" => |t| mm(t.rates_deg.x.to_radians());
        "ratePitch" => |t| mm(-t.rates_deg.y.to_radians());
        "rateYaw" => |t| mm(t.rates_deg.z.to_radians());
    }
    "pm" {
        "vbat" => |t| t.vbat;
        "vbatMV" => |t| t.vbat * 1000.0;
        "state" => |t| t.pm_state as f64;
        "batteryLevel" => |t| t.battery_level as f64;
    }
    "supervisor" {
        "info" => |t| t.supervisor_info as f64;
    }
    "sys" {
        "canfly" => |t| ((t.supervisor_info >> 3) & 1) as f64;
        "isFlying" => |t| ((t.supervisor_info >> 4) & 1) as f64;
        "isTumbled" => |t| ((t.supervisor_info >> 5) & 1) as f64;
    }
    "kalman" {
        "varX" => |t| t.var_pos.x;
        "varY" => |t| t.var_pos.y;
        "varZ" => |t| t.var_pos.z;
        "varPX" => |t| t.var_vel;
        "varPY" => |t| t.var_vel;
        "varPZ" => |t| t.var_vel;
        "varD0" => |t| t.var_att;
        "varD1" => |t| t.var_att;
        "varD2" => |t| t.var_att;
        "stateX" => |t| t.p.x;
        "stateY" => |t| t.p.y;
        "stateZ" => |t| t.p.z;
        "q0" => |t| t.q[3];
        "q1" => |t| t.q[0];
        "q2" => |t| t.q[1];
        "q3" => |t| t.q[2];
    }
    "locSrv" {
        "x" => |t| t.loc_srv.x;
        "y" => |t| t.loc_srv.y;
        "z" => |t| t.loc_srv.z;
    }
    "locSrvZ" {
        "tick" => |t| t.loc_srv_tick as f64;
    }
    "radio" {
        "rssi" => |t| t.rssi as f64;
        // A client that can read this is connected.
        "isConnected" => |_| 1.0;
    }
    "ctrltarget" {
        "x" => |t| t.target[0].x;
        "y" => |t| t.target[0].y;
        "z" => |t| t.target[0].z;
        "vx" => |t| t.target[1].x;
        "vy" => |t| t.target[1].y;
        "vz" => |t| t.target[1].z;
        "ax" => |t| t.target[2].x;
        "ay" => |t| t.target[2].y;
        "az" => |t| t.target[2].z;
    }
    "stabilizer" {
        "roll" => |t| t.stabilizer[0];
        "pitch" => |t| t.stabilizer[1];
        "yaw" => |t| t.stabilizer[2];
        "thrust" => |t| t.stabilizer[3];
    }
    "motor" {
        "m1" => |t| t.motors[0] as f64;
        "m2" => |t| t.motors[1] as f64;
        "m3" => |t| t.motors[2] as f64;
        "m4" => |t| t.motors[3] as f64;
    }
};

fn zero(_: &Telemetry) -> f64 {
    0.0
}

/// Every log variable of the stock firmware ([`stock_toc::LOG`]), in TOC order (ids are
/// indices), reading the telemetry where the simulator models the variable.
pub static LOG_VARS: LazyLock<Vec<LogVar>> = LazyLock::new(|| {
    let vars: Vec<LogVar> = stock_toc::entries(stock_toc::LOG)
        .into_iter()
        .map(|e| LogVar {
            group: e.group,
            name: e.name,
            kind: e.kind,
            core: e.flags & toc::CORE != 0,
            read: MODELLED
                .iter()
                .find(|r| r.group == e.group && r.name == e.name)
                .map_or(zero, |r| r.read),
        })
        .collect();
    for r in MODELLED {
        assert!(
            vars.iter().any(|v| v.group == r.group && v.name == r.name),
            "modelled {}.{} is not a stock variable",
            r.group,
            r.name
        );
    }
    vars
});

/// The log TOC's CRC.
pub fn log_crc() -> u32 {
    toc::crc(LOG_VARS.iter().map(|v| Entry {
        group: v.group,
        name: v.name,
        type_byte: toc::log_type_byte(v.kind, v.core),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_groups_contiguous() {
        let mut seen = std::collections::HashSet::new();
        let mut groups: Vec<&str> = Vec::new();
        for v in LOG_VARS.iter() {
            assert!(seen.insert((v.group, v.name)), "{v:?} twice");
            if groups.last() != Some(&v.group) {
                assert!(!groups.contains(&v.group), "group {} split", v.group);
                groups.push(v.group);
            }
        }
        assert!(LOG_VARS.len() < 65535);
    }

    fn var(g: &str, n: &str) -> &'static LogVar {
        LOG_VARS
            .iter()
            .find(|v| v.group == g && v.name == n)
            .unwrap_or_else(|| panic!("no {g}.{n}"))
    }

    #[test]
    fn the_stock_firmware_toc() {
        // crazyflie-firmware 2026.08, cf2_defconfig: 567 log variables in 55 groups.
        assert_eq!(LOG_VARS.len(), 567);
        let groups: std::collections::HashSet<_> = LOG_VARS.iter().map(|v| v.group).collect();
        assert_eq!(groups.len(), 55);
        for (g, n, kind, core) in [
            ("stateEstimate", "x", Kind::F32, true),
            ("stateEstimate", "qw", Kind::F32, true),
            ("stateEstimateZ", "quat", Kind::U32, false),
            ("pm", "vbat", Kind::F32, true),
            ("pm", "state", Kind::I8, true),
            ("kalman", "stateX", Kind::F32, false),
            ("ctrltarget", "x", Kind::F32, true),
            ("motor", "m1", Kind::U16, true),
            ("motor", "m4req", Kind::I32, false),
            ("stabilizer", "thrust", Kind::F32, false),
            ("locSrvZ", "tick", Kind::U16, true),
            ("radio", "rssi", Kind::U8, true),
            ("supervisor", "info", Kind::U16, false),
            ("gyro", "x", Kind::F32, true),
            ("lighthouse", "bsActive", Kind::U16, true),
            ("health", "motorPass", Kind::U8, true),
            ("ctrlINDI", "rate_d[0]", Kind::F32, false),
        ] {
            let v = var(g, n);
            assert_eq!((v.kind, v.core), (kind, core), "{g}.{n}");
        }
        // Unmodelled variables exist and read 0.
        let t = Telemetry {
            vbat: 4.0,
            ..Default::default()
        };
        assert_eq!(var("pm", "chargeCurrent").value(&t), Value::F32(0.0));
        assert_eq!(var("pm", "vbat").value(&t), Value::F32(4.0));
    }

    #[test]
    fn scaled_variables() {
        let t = Telemetry {
            p: Vector3::new(1.2345, 0.0, 100.0),
            rpy_deg: Vector3::new(0.0, 10.0, 0.0),
            ..Default::default()
        };
        let get = |g: &str, n: &str| {
            LOG_VARS
                .iter()
                .find(|v| v.group == g && v.name == n)
                .unwrap()
                .value(&t)
        };
        assert_eq!(get("stateEstimateZ", "x"), Value::I16(1234));
        assert_eq!(get("stateEstimateZ", "z"), Value::I16(32767), "saturates");
        assert_eq!(get("stateEstimate", "pitch"), Value::F32(-10.0));
        assert_eq!(get("stateEstimateZ", "az"), Value::I16(9810));
    }
}
