//! Setpoint packets: legacy roll/pitch/yaw-rate/thrust on port 3 channel 0, generic setpoints on
//! port 7 channel 0, and the "notify setpoint stop" meta command on port 7 channel 1.
//!
//! The decoders turn wire values into [`crate::control::Setpoint`] in the simulator's
//! right-hand convention: the firmware's legacy inversions (pitch in RPYT and the angle
//! setpoints, yaw rate in RPYT and the "legacy" generic types) are undone here.

use nalgebra::{UnitQuaternion, Vector3};

use super::CrtpError;
use super::quaternion;
use super::wire::Reader;
use crate::control::{Setpoint, Vertical};

/// A legacy RPYT packet as sent: roll and pitch in degrees, yaw rate in deg/s, thrust 0..65535.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rpyt {
    /// Roll as on the wire, degrees.
    pub roll: f32,
    /// Pitch as on the wire (the library sends minus the user's pitch), degrees.
    pub pitch: f32,
    /// Yaw rate as on the wire (the firmware inverts it), deg/s.
    pub yaw_rate: f32,
    /// Thrust.
    pub thrust: u16,
}

/// Decodes a legacy RPYT payload (14 bytes; the firmware does not check the length, so a short
/// payload is read as zeros past its end, like the firmware's static buffer, and extra bytes
/// are ignored).
pub fn decode_rpyt(payload: &[u8]) -> Rpyt {
    let mut buf = [0u8; 14];
    let n = payload.len().min(14);
    buf[..n].copy_from_slice(&payload[..n]);
    let f = |k: usize| f32::from_le_bytes([buf[k], buf[k + 1], buf[k + 2], buf[k + 3]]);
    Rpyt {
        roll: f(0),
        pitch: f(4),
        yaw_rate: f(8),
        thrust: u16::from_le_bytes([buf[12], buf[13]]),
    }
}

/// A generic setpoint, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Generic {
    /// Type 0: stop the motors.
    Stop,
    /// Any other known type, as a controller setpoint.
    Setpoint(Setpoint),
    /// Type 11 with thrust as sent (raw, not subject to the RPYT thrust lock).
    Manual(Setpoint),
    /// A type the simulator does not emulate (3, cppm emulation): treated as a stop, with a
    /// note in the console.
    Unsupported(u8),
}

fn f32s<const N: usize>(r: &mut Reader<'_>) -> Result<[f64; N], CrtpError> {
    let mut out = [0.0; N];
    for v in &mut out {
        *v = r.f32()? as f64;
    }
    Ok(out)
}

/// Decodes a port 7 channel 0 payload. A length the firmware would assert on is an error (the
/// firmware reboots; the caller decides what that means).
pub fn decode_generic(payload: &[u8]) -> Result<Generic, CrtpError> {
    let (&kind, body) = payload.split_first().ok_or(CrtpError::Short {
        what: "generic setpoint",
        need: 1,
        got: 0,
    })?;
    let exact = |need: usize, what: &'static str| -> Result<(), CrtpError> {
        if body.len() == need {
            Ok(())
        } else if body.len() < need {
            Err(CrtpError::Short {
                what,
                need: need + 1,
                got: payload.len(),
            })
        } else {
            Err(CrtpError::TooLong { len: payload.len() })
        }
    };
    let mut r = Reader::new("generic setpoint", body);
    let out = match kind {
        // The firmware's stop decoder does not check the length.
        0 => Generic::Stop,
        1 | 8 => {
            exact(16, "velocity world setpoint")?;
            let [vx, vy, vz, yr] = f32s::<4>(&mut r)?;
            Generic::Setpoint(Setpoint::Velocity {
                v: Vector3::new(vx, vy, vz),
                body: false,
                yaw_rate: if kind == 1 { -yr } else { yr },
                z: None,
            })
        }
        2 | 9 => {
            exact(16, "z-distance setpoint")?;
            let [roll, pitch, yr, z] = f32s::<4>(&mut r)?;
            Generic::Setpoint(Setpoint::Attitude {
                roll,
                pitch: -pitch,
                yaw_rate: if kind == 2 { -yr } else { yr },
                vertical: Vertical::Height(z),
            })
        }
        3 => Generic::Unsupported(3),
        4 => {
            exact(16, "altitude-hold setpoint")?;
            let [roll, pitch, yr, vz] = f32s::<4>(&mut r)?;
            Generic::Setpoint(Setpoint::Attitude {
                roll,
                pitch: -pitch,
                yaw_rate: yr,
                vertical: Vertical::Rate(vz),
            })
        }
        5 | 10 => {
            exact(16, "hover setpoint")?;
            let [vx, vy, yr, z] = f32s::<4>(&mut r)?;
            Generic::Setpoint(Setpoint::Velocity {
                v: Vector3::new(vx, vy, 0.0),
                body: true,
                yaw_rate: if kind == 5 { -yr } else { yr },
                z: Some(z),
            })
        }
        6 => {
            exact(28, "full-state setpoint")?;
            let mut milli = [0.0; 9];
            for v in &mut milli {
                *v = r.i16()? as f64 / 1000.0;
            }
            let q = quaternion::decompress(r.u32()?);
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q[3] as f64,
                q[0] as f64,
                q[1] as f64,
                q[2] as f64,
            ));
            let yaw_deg = q.euler_angles().2.to_degrees();
            Generic::Setpoint(Setpoint::Position {
                p: Vector3::new(milli[0], milli[1], milli[2]),
                v: Vector3::new(milli[3], milli[4], milli[5]),
                a: Vector3::new(milli[6], milli[7], milli[8]),
                yaw_deg,
            })
        }
        7 => {
            // The firmware's position decoder does not check the length: missing bytes read
            // as zeros.
            let mut buf = [0u8; 16];
            let n = body.len().min(16);
            buf[..n].copy_from_slice(&body[..n]);
            let mut r = Reader::new("position setpoint", &buf);
            let [x, y, z, yaw] = f32s::<4>(&mut r)?;
            Generic::Setpoint(Setpoint::Position {
                p: Vector3::new(x, y, z),
                v: Vector3::zeros(),
                a: Vector3::zeros(),
                yaw_deg: yaw,
            })
        }
        11 => {
            exact(15, "manual setpoint")?;
            let [roll, pitch, yr] = f32s::<3>(&mut r)?;
            let thrust = r.u16()? as f64;
            let _rate_mode = r.u8()?;
            Generic::Manual(Setpoint::Attitude {
                roll,
                pitch: -pitch,
                yaw_rate: yr,
                vertical: Vertical::Thrust(thrust),
            })
        }
        // Unknown types leave the zeroed setpoint: a stop.
        _ => Generic::Stop,
    };
    Ok(out)
}

/// Decodes a port 7 channel 1 payload: `[0, remain_valid_ms u32]` is "notify setpoint stop";
/// anything else is an error (the firmware asserts on a wrong length).
pub fn decode_meta(payload: &[u8]) -> Result<u32, CrtpError> {
    let mut r = Reader::new("setpoint meta command", payload);
    match r.u8()? {
        0 if payload.len() == 5 => r.u32(),
        0 => Err(CrtpError::Short {
            what: "notify setpoint stop",
            need: 5,
            got: payload.len(),
        }),
        code => Err(CrtpError::Unknown {
            what: "setpoint meta command",
            code,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn f(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn velocity_world_exact_bytes() {
        let mut p = vec![8u8];
        p.extend(f(&[0.5, -0.25, 0.0, 10.0]));
        assert_eq!(p.len(), 17);
        assert_eq!(
            decode_generic(&p).unwrap(),
            Generic::Setpoint(Setpoint::Velocity {
                v: Vector3::new(0.5, -0.25, 0.0),
                body: false,
                yaw_rate: 10.0,
                z: None
            })
        );
        p[0] = 1;
        let Generic::Setpoint(Setpoint::Velocity { yaw_rate, .. }) = decode_generic(&p).unwrap()
        else {
            panic!()
        };
        assert_eq!(yaw_rate, -10.0, "legacy type inverts the yaw rate");
    }

    #[test]
    fn full_state_exact_bytes() {
        // x = 1.0 m, y = -0.5 m, z = 0.25 m, vx = 0.1 m/s, az = -0.002 m/s^2, identity.
        let mut p = vec![6u8];
        for v in [1000i16, -500, 250, 100, 0, 0, 0, 0, -2] {
            p.extend(v.to_le_bytes());
        }
        p.extend(0xC000_0000u32.to_le_bytes());
        p.extend([0u8; 6]);
        assert_eq!(p.len(), 29);
        let Generic::Setpoint(Setpoint::Position {
            p: pos,
            v,
            a,
            yaw_deg,
        }) = decode_generic(&p).unwrap()
        else {
            panic!()
        };
        assert_eq!(pos, Vector3::new(1.0, -0.5, 0.25));
        assert_eq!(v, Vector3::new(0.1, 0.0, 0.0));
        assert_eq!(a, Vector3::new(0.0, 0.0, -0.002));
        assert_eq!(yaw_deg, 0.0);
        // One byte short: the firmware would assert.
        assert!(decode_generic(&p[..28]).is_err());
    }

    #[test]
    fn rpyt_and_meta() {
        let mut p = f(&[1.0, -2.0, 3.0]);
        p.extend(40000u16.to_le_bytes());
        let r = decode_rpyt(&p);
        assert_eq!(
            (r.roll, r.pitch, r.yaw_rate, r.thrust),
            (1.0, -2.0, 3.0, 40000)
        );
        assert_eq!(decode_rpyt(&[]).thrust, 0);
        assert_eq!(decode_meta(&[0, 100, 0, 0, 0]), Ok(100));
        assert!(decode_meta(&[0, 1]).is_err());
        assert!(decode_meta(&[7, 0, 0, 0, 0]).is_err());
        assert_eq!(decode_generic(&[200]).unwrap(), Generic::Stop);
    }

    proptest! {
        /// Any payload decodes or is refused; never a panic.
        #[test]
        fn never_panics(p in prop::collection::vec(any::<u8>(), 0..31)) {
            let _ = decode_generic(&p);
            let _ = decode_meta(&p);
            let _ = decode_rpyt(&p);
        }
    }
}
