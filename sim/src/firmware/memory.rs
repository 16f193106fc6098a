//! The memory subsystem (port 4): the list of memories (channel 0), reads (1) and writes (2).
//! A Crazyflie 2.1 without decks has, in this order: the EEPROM (config block), the trajectory
//! memory of the high-level commander, and the memory tester.

use crate::crtp::{Packet, Writer, port};

const EIO: u8 = 5;

/// Memory type ids.
pub mod kind {
    /// EEPROM.
    pub const EEPROM: u8 = 0x00;
    /// Trajectory memory.
    pub const TRAJECTORY: u8 = 0x12;
    /// Memory tester.
    pub const TESTER: u8 = 0x15;
}

/// Size of the trajectory memory, bytes.
pub const TRAJECTORY_SIZE: usize = 4096;

#[derive(Debug, Clone, PartialEq)]
struct Memory {
    kind: u8,
    size: u32,
    data: Vec<u8>,
}

/// The memories.
#[derive(Debug, Clone, PartialEq)]
pub struct Memories {
    mems: Vec<Memory>,
}

/// What a memory request did.
#[derive(Debug, Clone, PartialEq)]
pub enum MemOutcome {
    /// The reply, if any.
    Reply(Option<Packet>),
    /// A request for a memory id that does not exist: the firmware asserts and reboots.
    Reboot,
}

impl Default for Memories {
    fn default() -> Self {
        Self::new()
    }
}

impl Memories {
    /// EEPROM (zeros), trajectory memory, memory tester.
    pub fn new() -> Self {
        Memories {
            mems: vec![
                Memory {
                    kind: kind::EEPROM,
                    size: 0x1FFF,
                    data: vec![0; 0x1FFF],
                },
                Memory {
                    kind: kind::TRAJECTORY,
                    size: TRAJECTORY_SIZE as u32,
                    data: vec![0; TRAJECTORY_SIZE],
                },
                Memory {
                    kind: kind::TESTER,
                    size: 0x1000,
                    data: Vec::new(),
                },
            ],
        }
    }

    /// The trajectory memory's bytes.
    pub fn trajectory(&self) -> &[u8] {
        &self.mems[1].data
    }

    /// Answers one packet on port 4.
    pub fn handle(&mut self, channel: u8, payload: &[u8]) -> MemOutcome {
        let n = self.mems.len();
        match channel {
            0 => match payload {
                [1, ..] => {
                    MemOutcome::Reply(Some(Writer::new(port::MEM, 0).u8(1).u8(n as u8).build()))
                }
                [2, id, ..] => match self.mems.get(*id as usize) {
                    Some(m) => MemOutcome::Reply(Some(
                        Writer::new(port::MEM, 0)
                            .u8(2)
                            .u8(*id)
                            .u8(m.kind)
                            .u32(m.size)
                            .bytes(&[0; 8])
                            .build(),
                    )),
                    None => MemOutcome::Reboot,
                },
                _ => MemOutcome::Reply(None),
            },
            1 | 2 => {
                if payload.len() < 5 {
                    return MemOutcome::Reply(None);
                }
                let id = payload[0] as usize;
                let addr =
                    u32::from_le_bytes([payload[1], payload[2], payload[3], payload[4]]) as usize;
                let Some(m) = self.mems.get_mut(id) else {
                    return MemOutcome::Reboot;
                };
                let head = Writer::new(port::MEM, channel).bytes(&payload[..5]);
                if channel == 1 {
                    let len = payload.get(5).copied().unwrap_or(0) as usize;
                    if len > 24 {
                        // The reply would not fit in a packet: the firmware asserts.
                        return MemOutcome::Reboot;
                    }
                    if addr + len > m.size as usize {
                        return MemOutcome::Reply(Some(head.u8(EIO).build()));
                    }
                    let bytes: Vec<u8> = if m.kind == kind::TESTER {
                        (0..len).map(|k| ((addr + k) & 0xFF) as u8).collect()
                    } else {
                        m.data[addr..addr + len].to_vec()
                    };
                    MemOutcome::Reply(Some(head.u8(0).bytes(&bytes).build()))
                } else {
                    let data = &payload[5..];
                    if addr + data.len() > m.size as usize {
                        return MemOutcome::Reply(Some(head.u8(EIO).build()));
                    }
                    if m.kind != kind::TESTER {
                        m.data[addr..addr + data.len()].copy_from_slice(data);
                    }
                    MemOutcome::Reply(Some(head.u8(0).build()))
                }
            }
            _ => MemOutcome::Reply(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reply(o: MemOutcome) -> Vec<u8> {
        match o {
            MemOutcome::Reply(Some(p)) => p.payload().to_vec(),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn list_read_write() {
        let mut m = Memories::new();
        assert_eq!(reply(m.handle(0, &[1])), vec![1, 3]);
        let info = reply(m.handle(0, &[2, 1]));
        assert_eq!(info.len(), 15);
        assert_eq!(&info[..7], &[2, 1, 0x12, 0, 16, 0, 0]);
        assert_eq!(m.handle(0, &[2, 9]), MemOutcome::Reboot);
        assert_eq!(
            reply(m.handle(2, &[1, 4, 0, 0, 0, 7, 8])),
            vec![1, 4, 0, 0, 0, 0]
        );
        assert_eq!(
            reply(m.handle(1, &[1, 4, 0, 0, 0, 2])),
            vec![1, 4, 0, 0, 0, 0, 7, 8]
        );
        assert_eq!(&m.trajectory()[4..6], &[7, 8]);
        assert_eq!(
            reply(m.handle(1, &[1, 0xFF, 0x0F, 0, 0, 2])),
            vec![1, 0xFF, 0x0F, 0, 0, EIO]
        );
        assert_eq!(
            reply(m.handle(1, &[2, 0xFE, 0, 0, 0, 3])),
            vec![2, 0xFE, 0, 0, 0, 0, 0xFE, 0xFF, 0]
        );
    }
}
