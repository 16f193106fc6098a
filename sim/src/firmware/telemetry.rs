//! What the firmware knows at one tick, and the log variables that read it (the firmware's
//! names, types and units).

use nalgebra::Vector3;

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

macro_rules! vars {
    ($( $group:literal { $( $name:literal : $kind:ident $(, $core:ident)? => $read:expr );* $(;)? } )*) => {
        &[ $( $( LogVar {
            group: $group,
            name: $name,
            kind: Kind::$kind,
            core: vars!(@core $($core)?),
            read: $read,
        }, )* )* ]
    };
    (@core core) => { true };
    (@core) => { false };
}

fn mm(x: f64) -> f64 {
    (x * 1000.0).clamp(-32768.0, 32767.0)
}

/// Every log variable, in TOC order (ids are indices).
pub static LOG_VARS: &[LogVar] = vars! {
    "stateEstimate" {
        "x": F32, core => |t| t.p.x;
        "y": F32, core => |t| t.p.y;
        "z": F32, core => |t| t.p.z;
        "vx": F32, core => |t| t.v.x;
        "vy": F32, core => |t| t.v.y;
        "vz": F32, core => |t| t.v.z;
        "ax": F32, core => |t| t.a_g.x;
        "ay": F32, core => |t| t.a_g.y;
        "az": F32, core => |t| t.a_g.z;
        "roll": F32, core => |t| t.rpy_deg.x;
        // The firmware logs pitch in its legacy convention: nose up positive.
        "pitch": F32, core => |t| -t.rpy_deg.y;
        "yaw": F32, core => |t| t.rpy_deg.z;
        "qx": F32, core => |t| t.q[0];
        "qy": F32, core => |t| t.q[1];
        "qz": F32, core => |t| t.q[2];
        "qw": F32, core => |t| t.q[3];
    }
    "stateEstimateZ" {
        "x": I16 => |t| mm(t.p.x);
        "y": I16 => |t| mm(t.p.y);
        "z": I16 => |t| mm(t.p.z);
        "vx": I16 => |t| mm(t.v.x);
        "vy": I16 => |t| mm(t.v.y);
        "vz": I16 => |t| mm(t.v.z);
        "ax": I16 => |t| mm(t.a_g.x * 9.81);
        "ay": I16 => |t| mm(t.a_g.y * 9.81);
        "az": I16 => |t| mm((t.a_g.z + 1.0) * 9.81);
        "quat": U32 => |t| quaternion::compress(t.q.map(|v| v as f32)) as f64;
        "rateRoll": I16 => |t| mm(t.rates_deg.x.to_radians());
        "ratePitch": I16 => |t| mm(-t.rates_deg.y.to_radians());
        "rateYaw": I16 => |t| mm(t.rates_deg.z.to_radians());
    }
    "pm" {
        "vbat": F32, core => |t| t.vbat;
        "vbatMV": U16 => |t| t.vbat * 1000.0;
        "state": I8, core => |t| t.pm_state as f64;
        "batteryLevel": U8, core => |t| t.battery_level as f64;
    }
    "supervisor" {
        "info": U16 => |t| t.supervisor_info as f64;
    }
    "sys" {
        "canfly": U8, core => |t| ((t.supervisor_info >> 3) & 1) as f64;
        "isFlying": U8, core => |t| ((t.supervisor_info >> 4) & 1) as f64;
        "isTumbled": U8, core => |t| ((t.supervisor_info >> 5) & 1) as f64;
    }
    "kalman" {
        "varX": F32 => |t| t.var_pos.x;
        "varY": F32 => |t| t.var_pos.y;
        "varZ": F32 => |t| t.var_pos.z;
        "varPX": F32 => |t| t.var_vel;
        "varPY": F32 => |t| t.var_vel;
        "varPZ": F32 => |t| t.var_vel;
        "varD0": F32 => |t| t.var_att;
        "varD1": F32 => |t| t.var_att;
        "varD2": F32 => |t| t.var_att;
        "stateX": F32 => |t| t.p.x;
        "stateY": F32 => |t| t.p.y;
        "stateZ": F32 => |t| t.p.z;
    }
    "locSrv" {
        "x": F32 => |t| t.loc_srv.x;
        "y": F32 => |t| t.loc_srv.y;
        "z": F32 => |t| t.loc_srv.z;
    }
    "locSrvZ" {
        "tick": U16 => |t| t.loc_srv_tick as f64;
    }
    "radio" {
        "rssi": U8, core => |t| t.rssi as f64;
    }
    "ctrltarget" {
        "x": F32, core => |t| t.target[0].x;
        "y": F32, core => |t| t.target[0].y;
        "z": F32, core => |t| t.target[0].z;
        "vx": F32, core => |t| t.target[1].x;
        "vy": F32, core => |t| t.target[1].y;
        "vz": F32, core => |t| t.target[1].z;
        "ax": F32, core => |t| t.target[2].x;
        "ay": F32, core => |t| t.target[2].y;
        "az": F32, core => |t| t.target[2].z;
    }
    "stabilizer" {
        "roll": F32, core => |t| t.stabilizer[0];
        "pitch": F32, core => |t| t.stabilizer[1];
        "yaw": F32, core => |t| t.stabilizer[2];
        "thrust": F32, core => |t| t.stabilizer[3];
    }
    "motor" {
        "m1": U32 => |t| t.motors[0] as f64;
        "m2": U32 => |t| t.motors[1] as f64;
        "m3": U32 => |t| t.motors[2] as f64;
        "m4": U32 => |t| t.motors[3] as f64;
    }
};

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
        for v in LOG_VARS {
            assert!(seen.insert((v.group, v.name)), "{v:?} twice");
            if groups.last() != Some(&v.group) {
                assert!(!groups.contains(&v.group), "group {} split", v.group);
                groups.push(v.group);
            }
        }
        assert!(LOG_VARS.len() < 65535);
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
