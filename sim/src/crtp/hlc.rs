//! High-level commander packets (port 8, channel 0): `[cmd, payload]`. Every packet is answered
//! `[cmd, data[1], data[2], ret]`, see [`reply`]. Distances in metres, yaw in radians,
//! durations in seconds, all f32; booleans are bytes.

use super::wire::Reader;
use super::{CrtpError, Packet, Writer, port};

/// ret: done (or not for this group).
pub const OK: u8 = 0;
/// ret: the planner refused (take-off while flying, land while landing).
pub const REFUSED: u8 = 1;
/// ret: unknown command or bad trajectory.
pub const ENOEXEC: u8 = 8;
/// ret: the supervisor does not allow flight.
pub const EBUSY: u8 = 16;

/// A decoded high-level command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HlCommand {
    /// 0: set this drone's group mask.
    SetGroupMask(u8),
    /// 1, 7, 9: take off to `height` (absolute, or relative to the current z).
    Takeoff {
        /// Group.
        group: u8,
        /// Target height, m.
        height: f32,
        /// Whether `height` is added to the current z (type 9 only).
        relative: bool,
        /// Target yaw, rad (None: keep the current yaw).
        yaw: Option<f32>,
        /// Duration, s; or for type 9 the velocity (m/s), see `by_velocity`.
        duration: f32,
        /// Type 9/10: `duration` is a velocity.
        by_velocity: bool,
    },
    /// 2, 8, 10: land to `height`.
    Land {
        /// Group.
        group: u8,
        /// Target height, m.
        height: f32,
        /// Whether `height` is subtracted from the current z (type 10 only).
        relative: bool,
        /// Target yaw, rad (None: keep).
        yaw: Option<f32>,
        /// Duration, s (or velocity for type 10).
        duration: f32,
        /// Type 10: `duration` is a velocity.
        by_velocity: bool,
    },
    /// 3: stop (motors off).
    Stop {
        /// Group.
        group: u8,
    },
    /// 4, 12: go to a point.
    GoTo {
        /// Group.
        group: u8,
        /// Relative to the current setpoint.
        relative: bool,
        /// Straight line instead of a smooth polynomial (type 12 only; treated as smooth).
        linear: bool,
        /// Target, m.
        x: f32,
        /// Target, m.
        y: f32,
        /// Target, m.
        z: f32,
        /// Target yaw, rad.
        yaw: f32,
        /// Duration, s.
        duration: f32,
    },
    /// 11: spiral (not emulated: answered ENOEXEC).
    Spiral {
        /// Group.
        group: u8,
    },
    /// 5, 13: start a defined trajectory.
    StartTrajectory {
        /// Group.
        group: u8,
        /// Add the current position.
        relative_position: bool,
        /// Add the current yaw.
        relative_yaw: bool,
        /// Fly it backwards.
        reversed: bool,
        /// Trajectory id.
        id: u8,
        /// Time scale.
        time_scale: f32,
    },
    /// 6: define a trajectory stored in trajectory memory.
    DefineTrajectory {
        /// Trajectory id (< 31).
        id: u8,
        /// 1 = memory.
        location: u8,
        /// 0 = poly4d, 1 = compressed.
        kind: u8,
        /// Byte offset in trajectory memory.
        offset: u32,
        /// Number of pieces.
        pieces: u8,
    },
}

fn flag(r: &mut Reader<'_>) -> Result<bool, CrtpError> {
    Ok(r.u8()? != 0)
}

/// Decodes a port 8 payload.
pub fn decode(payload: &[u8]) -> Result<HlCommand, CrtpError> {
    let mut r = Reader::new("high-level command", payload);
    let cmd = r.u8()?;
    Ok(match cmd {
        0 => HlCommand::SetGroupMask(r.u8()?),
        1 | 2 => {
            let (group, height, duration) = (r.u8()?, r.f32()?, r.f32()?);
            if cmd == 1 {
                HlCommand::Takeoff {
                    group,
                    height,
                    relative: false,
                    yaw: Some(0.0),
                    duration,
                    by_velocity: false,
                }
            } else {
                HlCommand::Land {
                    group,
                    height,
                    relative: false,
                    yaw: None,
                    duration,
                    by_velocity: false,
                }
            }
        }
        3 => HlCommand::Stop { group: r.u8()? },
        4 | 12 => {
            let group = r.u8()?;
            let relative = flag(&mut r)?;
            let linear = if cmd == 12 { flag(&mut r)? } else { false };
            HlCommand::GoTo {
                group,
                relative,
                linear,
                x: r.f32()?,
                y: r.f32()?,
                z: r.f32()?,
                yaw: r.f32()?,
                duration: r.f32()?,
            }
        }
        5 | 13 => {
            let group = r.u8()?;
            let relative_position = flag(&mut r)?;
            let relative_yaw = if cmd == 13 { flag(&mut r)? } else { false };
            HlCommand::StartTrajectory {
                group,
                relative_position,
                relative_yaw,
                reversed: flag(&mut r)?,
                id: r.u8()?,
                time_scale: r.f32()?,
            }
        }
        6 => HlCommand::DefineTrajectory {
            id: r.u8()?,
            location: r.u8()?,
            kind: r.u8()?,
            offset: r.u32()?,
            pieces: r.u8()?,
        },
        7 | 8 => {
            let group = r.u8()?;
            let height = r.f32()?;
            let yaw = r.f32()?;
            let use_current = flag(&mut r)?;
            let duration = r.f32()?;
            let yaw = (!use_current).then_some(yaw);
            if cmd == 7 {
                HlCommand::Takeoff {
                    group,
                    height,
                    relative: false,
                    yaw,
                    duration,
                    by_velocity: false,
                }
            } else {
                HlCommand::Land {
                    group,
                    height,
                    relative: false,
                    yaw,
                    duration,
                    by_velocity: false,
                }
            }
        }
        9 | 10 => {
            let group = r.u8()?;
            let height = r.f32()?;
            let relative = flag(&mut r)?;
            let yaw = r.f32()?;
            let use_current = flag(&mut r)?;
            let velocity = r.f32()?;
            let yaw = (!use_current).then_some(yaw);
            if cmd == 9 {
                HlCommand::Takeoff {
                    group,
                    height,
                    relative,
                    yaw,
                    duration: velocity,
                    by_velocity: true,
                }
            } else {
                HlCommand::Land {
                    group,
                    height,
                    relative,
                    yaw,
                    duration: velocity,
                    by_velocity: true,
                }
            }
        }
        11 => HlCommand::Spiral { group: r.u8()? },
        code => {
            return Err(CrtpError::Unknown {
                what: "high-level command",
                code,
            });
        }
    })
}

/// The firmware's answer to any port 8 packet: `[cmd, data[1], data[2], ret]` (absent bytes 0).
pub fn reply(request: &[u8], ret: u8) -> Packet {
    let b = |k: usize| request.get(k).copied().unwrap_or(0);
    Writer::new(port::HIGH_LEVEL_COMMANDER, 0)
        .u8(b(0))
        .u8(b(1))
        .u8(b(2))
        .u8(ret)
        .build()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn bytes(parts: &[&[u8]]) -> Vec<u8> {
        parts.concat()
    }

    #[test]
    fn takeoff2_exact_bytes() {
        let p = bytes(&[
            &[7, 0],
            &0.5f32.to_le_bytes(),
            &0.0f32.to_le_bytes(),
            &[1],
            &2.0f32.to_le_bytes(),
        ]);
        assert_eq!(p.len(), 15);
        assert_eq!(
            decode(&p).unwrap(),
            HlCommand::Takeoff {
                group: 0,
                height: 0.5,
                relative: false,
                yaw: None,
                duration: 2.0,
                by_velocity: false
            }
        );
        assert_eq!(reply(&p, OK).to_bytes(), vec![0x80, 7, 0, 0, 0]);
    }

    #[test]
    fn go_to2_exact_bytes() {
        let mut p = vec![12, 3, 1, 0];
        for v in [1.0f32, 2.0, 0.5, 0.1, 3.0] {
            p.extend(v.to_le_bytes());
        }
        assert_eq!(p.len(), 24);
        let HlCommand::GoTo {
            group,
            relative,
            x,
            duration,
            ..
        } = decode(&p).unwrap()
        else {
            panic!()
        };
        assert_eq!((group, relative, x, duration), (3, true, 1.0, 3.0));
    }

    #[test]
    fn short_and_unknown_are_errors() {
        assert!(decode(&[]).is_err());
        assert!(decode(&[7, 0, 1]).is_err());
        assert!(matches!(
            decode(&[99]),
            Err(CrtpError::Unknown { code: 99, .. })
        ));
        assert_eq!(reply(&[99], ENOEXEC).payload(), &[99, 0, 0, 8]);
    }

    proptest! {
        #[test]
        fn never_panics(p in prop::collection::vec(any::<u8>(), 0..31)) {
            let _ = decode(&p);
            let _ = reply(&p, 0);
        }
    }
}
