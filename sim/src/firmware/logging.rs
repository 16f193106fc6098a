//! The log subsystem: the TOC (port 5 channel 0), log blocks (channel 1) and log data
//! (channel 2), as the firmware answers them.

use super::telemetry::{LOG_VARS, Telemetry, log_crc};
use super::toc;
use super::value::Kind;
use crate::crtp::{Packet, Writer, port};

/// Most blocks at once.
pub const MAX_BLOCKS: usize = 16;
/// Most variables over all blocks.
pub const MAX_OPS: usize = 128;
/// Most bytes of values in one block.
pub const MAX_LEN: usize = 26;

const ENOENT: u8 = 2;
const E2BIG: u8 = 7;
const ENOEXEC: u8 = 8;
const ENOMEM: u8 = 12;
const EEXIST: u8 = 17;

#[derive(Debug, Clone, PartialEq)]
struct Block {
    id: u8,
    vars: Vec<(u16, Kind)>,
    period_ms: u64,
    next_ms: u64,
    running: bool,
    once: bool,
}

impl Block {
    fn len(&self) -> usize {
        self.vars.iter().map(|(_, k)| k.width()).sum()
    }
}

/// The log subsystem's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Logging {
    crc: u32,
    blocks: Vec<Block>,
}

impl Default for Logging {
    fn default() -> Self {
        Self::new()
    }
}

impl Logging {
    /// No blocks.
    pub fn new() -> Self {
        Logging {
            crc: log_crc(),
            blocks: Vec::new(),
        }
    }

    /// Number of variables in use over all blocks.
    fn ops(&self) -> usize {
        self.blocks.iter().map(|b| b.vars.len()).sum()
    }

    /// Deletes every block.
    pub fn reset(&mut self) {
        self.blocks.clear();
    }

    /// Number of blocks.
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Answers a TOC request (channel 0).
    pub fn toc(&self, payload: &[u8]) -> Option<Packet> {
        match payload.first()? {
            3 => Some(
                Writer::new(port::LOG, 0)
                    .u8(3)
                    .u16(LOG_VARS.len() as u16)
                    .u32(self.crc)
                    .u8(MAX_BLOCKS as u8)
                    .u8(MAX_OPS as u8)
                    .build(),
            ),
            2 => {
                let id = match payload.get(1..3) {
                    Some(b) => u16::from_le_bytes([b[0], b[1]]),
                    None => return Some(Writer::new(port::LOG, 0).u8(2).build()),
                };
                let item = match LOG_VARS.get(id as usize) {
                    Some(v) => toc::item_reply(id, v.kind.log_code(), v.group, v.name),
                    None => vec![2],
                };
                Packet::new(port::LOG, 0, &item).ok()
            }
            _ => None,
        }
    }

    fn append(&mut self, at: usize, items: &[u8]) -> u8 {
        for item in items.chunks(3) {
            if item.len() < 3 {
                break;
            }
            let Some(kind) = Kind::from_log_code(item[0] & 0x0F) else {
                return ENOENT;
            };
            let var = u16::from_le_bytes([item[1], item[2]]);
            if var as usize >= LOG_VARS.len() {
                return ENOENT;
            }
            if self.blocks[at].len() + kind.width() > MAX_LEN {
                return E2BIG;
            }
            if self.ops() >= MAX_OPS {
                return ENOMEM;
            }
            self.blocks[at].vars.push((var, kind));
        }
        0
    }

    /// Answers a control request (channel 1): every command gets `[cmd, id, ret]`.
    pub fn control(&mut self, payload: &[u8], now_ms: u64) -> Option<Packet> {
        let cmd = *payload.first()?;
        let id = payload.get(1).copied().unwrap_or(0);
        let find = |blocks: &Vec<Block>| blocks.iter().position(|b| b.id == id);
        let ret = match cmd {
            2 => match find(&self.blocks) {
                Some(k) => {
                    self.blocks.remove(k);
                    0
                }
                None => ENOENT,
            },
            3 | 8 => match find(&self.blocks) {
                Some(k) => {
                    let period = if cmd == 3 {
                        payload.get(2).map_or(0, |&p| p as u64 * 10)
                    } else {
                        payload
                            .get(2..4)
                            .map_or(0, |b| u16::from_le_bytes([b[0], b[1]]) as u64)
                    };
                    let b = &mut self.blocks[k];
                    b.running = true;
                    b.once = period == 0;
                    b.period_ms = period;
                    b.next_ms = now_ms + period.max(1);
                    0
                }
                None => ENOENT,
            },
            4 => match find(&self.blocks) {
                Some(k) => {
                    self.blocks[k].running = false;
                    0
                }
                None => ENOENT,
            },
            5 => {
                self.reset();
                0
            }
            6 => {
                if find(&self.blocks).is_some() {
                    EEXIST
                } else if self.blocks.len() >= MAX_BLOCKS {
                    ENOMEM
                } else {
                    self.blocks.push(Block {
                        id,
                        vars: Vec::new(),
                        period_ms: 0,
                        next_ms: 0,
                        running: false,
                        once: false,
                    });
                    let at = self.blocks.len() - 1;
                    self.append(at, payload.get(2..).unwrap_or_default())
                }
            }
            7 => match find(&self.blocks) {
                Some(k) => self.append(k, payload.get(2..).unwrap_or_default()),
                None => ENOENT,
            },
            _ => ENOEXEC,
        };
        Some(Writer::new(port::LOG, 1).u8(cmd).u8(id).u8(ret).build())
    }

    /// Whether some block sends data at `now_ms`.
    pub fn due(&self, now_ms: u64) -> bool {
        self.blocks.iter().any(|b| b.running && now_ms >= b.next_ms)
    }

    /// The log data packets due at `now_ms`, sampled from `t`.
    pub fn tick(&mut self, now_ms: u64, t: &Telemetry, out: &mut Vec<Packet>) {
        for b in &mut self.blocks {
            if !b.running || now_ms < b.next_ms {
                continue;
            }
            let mut data = Vec::with_capacity(30);
            data.push(b.id);
            data.extend(&(now_ms as u32).to_le_bytes()[..3]);
            for &(var, kind) in &b.vars {
                LOG_VARS[var as usize].value(t).encode_as(kind, &mut data);
            }
            if let Ok(p) = Packet::new(port::LOG, 2, &data) {
                out.push(p);
            }
            if b.once {
                b.running = false;
            } else {
                b.next_ms += b.period_ms;
                if b.next_ms <= now_ms {
                    b.next_ms = now_ms + b.period_ms;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn var(name: &str) -> u16 {
        let (g, n) = name.split_once('.').unwrap();
        LOG_VARS
            .iter()
            .position(|v| v.group == g && v.name == n)
            .unwrap() as u16
    }

    #[test]
    fn info_and_items() {
        let l = Logging::new();
        let info = l.toc(&[3]).unwrap();
        assert_eq!(info.payload().len(), 9);
        assert_eq!(info.payload()[7..], [16, 128]);
        // The stock TOC starts with the active-marker deck's uint8 variables.
        let item = l.toc(&[2, 0, 0]).unwrap();
        assert_eq!(&item.payload()[..4], &[2, 0, 0, 1]);
        let [a, b] = var("stateEstimate.x").to_le_bytes();
        let item = l.toc(&[2, a, b]).unwrap();
        assert_eq!(&item.payload()[..4], &[2, a, b, 7]);
        assert_eq!(l.toc(&[2, 0xFF, 0xFF]).unwrap().payload(), &[2]);
        assert_eq!(l.toc(&[0]), None, "v1 commands get no answer");
    }

    #[test]
    fn block_life_cycle_and_data() {
        let mut l = Logging::new();
        let x = var("stateEstimate.x").to_le_bytes();
        let z = var("stateEstimateZ.z").to_le_bytes();
        let r = l.control(&[6, 3, 7, x[0], x[1], 5, z[0], z[1]], 0).unwrap();
        assert_eq!(r.payload(), &[6, 3, 0]);
        assert_eq!(l.control(&[6, 3], 0).unwrap().payload(), &[6, 3, EEXIST]);
        assert_eq!(l.control(&[3, 3, 1], 100).unwrap().payload(), &[3, 3, 0]);
        let t = Telemetry {
            p: Vector3::new(1.5, 0.0, 0.25),
            ..Default::default()
        };
        let mut out = Vec::new();
        for ms in 100..=130 {
            l.tick(ms, &t, &mut out);
        }
        assert_eq!(out.len(), 3, "every 10 ms");
        let d = out[0].payload();
        assert_eq!(d[0], 3);
        assert_eq!(&d[1..4], &110u32.to_le_bytes()[..3]);
        assert_eq!(&d[4..8], &1.5f32.to_le_bytes());
        assert_eq!(&d[8..10], &250i16.to_le_bytes());
        assert_eq!(l.control(&[4, 3], 0).unwrap().payload(), &[4, 3, 0]);
        assert_eq!(l.control(&[2, 3], 0).unwrap().payload(), &[2, 3, 0]);
        assert_eq!(l.control(&[2, 3], 0).unwrap().payload(), &[2, 3, ENOENT]);
        assert_eq!(l.control(&[0, 1], 0).unwrap().payload(), &[0, 1, ENOEXEC]);
        assert_eq!(l.control(&[5], 0).unwrap().payload(), &[5, 0, 0]);
    }

    #[test]
    fn limits() {
        let mut l = Logging::new();
        let x = var("stateEstimate.x").to_le_bytes();
        let mut req = vec![6, 1];
        for _ in 0..7 {
            req.extend([7, x[0], x[1]]);
        }
        assert_eq!(
            l.control(&req, 0).unwrap().payload(),
            &[6, 1, E2BIG],
            "7 floats > 26 bytes"
        );
        for id in 2..=16 {
            assert_eq!(l.control(&[6, id], 0).unwrap().payload()[2], 0);
        }
        assert_eq!(l.control(&[6, 17], 0).unwrap().payload(), &[6, 17, ENOMEM]);
        assert_eq!(
            l.control(&[7, 2, 7, 0xFF, 0xFF], 0).unwrap().payload(),
            &[7, 2, ENOENT]
        );
    }
}
