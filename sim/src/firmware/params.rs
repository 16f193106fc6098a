//! The parameter subsystem: the TOC (port 2 channel 0), read (1), write (2) and the misc
//! channel (3), as the firmware answers them. The firmware reacts to a write through the name
//! [`Params::handle`] returns.

use super::stock_toc;
use super::toc::{self, EXTENDED, Entry, READ_ONLY};
use super::value::Value;
use crate::crtp::{Packet, Writer, port};

const ENOENT: u8 = 2;
const EACCES: u8 = 13;
const EINVAL: u8 = 22;

/// One parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Group.
    pub group: &'static str,
    /// Name.
    pub name: &'static str,
    /// Flags: [`CORE`](toc::CORE), [`READ_ONLY`], [`EXTENDED`] (persistent).
    pub flags: u8,
    /// Current value.
    pub value: Value,
    /// Value at boot (what "get default" answers).
    pub default: Value,
    /// Persistently stored value, if any.
    pub stored: Option<Value>,
}

impl Param {
    fn type_byte(&self) -> u8 {
        self.value.kind().param_code() | self.flags
    }
}

/// Every parameter of the stock firmware ([`stock_toc::PARAMS`]) with its boot value, as the
/// simulated Crazyflie 2.1 has them: a Lighthouse deck attached (`deck.bcLighthouse4` 1), Kalman
/// estimator, PID controller; `address` gives `cpu.id2`.
pub fn default_params(address: u64) -> Vec<Param> {
    let mut params: Vec<Param> = stock_toc::entries(stock_toc::PARAMS)
        .into_iter()
        .map(|e| Param {
            group: e.group,
            name: e.name,
            flags: e.flags,
            value: Value::from_f64(e.kind, 0.0),
            default: Value::from_f64(e.kind, 0.0),
            stored: None,
        })
        .collect();
    let simulated = [
        ("cpu.flash", 1024.0),
        ("cpu.id0", f64::from(0x0043_0041u32)),
        ("cpu.id1", f64::from(0x3135_5110u32)),
        ("cpu.id2", f64::from(address as u32)),
        ("deck.bcLighthouse4", 1.0),
        ("firmware.revision0", f64::from(0x2a18_fc29u32)),
        ("flightmode.stabModeRoll", 1.0),
        ("flightmode.stabModePitch", 1.0),
        ("stabilizer.estimator", 2.0),
        ("stabilizer.controller", 1.0),
    ];
    for &(full, x) in stock_toc::PARAM_DEFAULTS.iter().chain(&simulated) {
        let (g, n) = full.split_once('.').expect("group.name");
        let p = params
            .iter_mut()
            .find(|p| p.group == g && p.name == n)
            .unwrap_or_else(|| panic!("no parameter {full}"));
        p.value = Value::from_f64(p.value.kind(), x);
        p.default = p.value;
    }
    params
}

/// The parameter subsystem's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    params: Vec<Param>,
    crc: u32,
}

/// What a param request did.
#[derive(Debug, Clone, PartialEq)]
pub struct Handled {
    /// The reply, if the firmware sends one.
    pub reply: Option<Packet>,
    /// `group.name` of a parameter whose value was written.
    pub written: Option<String>,
}

fn reply(reply: Option<Packet>) -> Handled {
    Handled {
        reply,
        written: None,
    }
}

impl Params {
    /// The table `params` (groups contiguous).
    pub fn new(params: Vec<Param>) -> Self {
        // Differs from the log TOC's CRC because the entries differ (a test checks it):
        // crazyflie-lib keys its TOC cache by CRC alone.
        let crc = toc::crc(params.iter().map(|p| Entry {
            group: p.group,
            name: p.name,
            type_byte: p.type_byte(),
        }));
        Params { params, crc }
    }

    /// The id of `group.name`.
    pub fn id(&self, full: &str) -> Option<usize> {
        let (g, n) = full.split_once('.')?;
        self.params.iter().position(|p| p.group == g && p.name == n)
    }

    /// The value of `group.name`.
    pub fn get(&self, full: &str) -> Option<Value> {
        self.id(full).map(|k| self.params[k].value)
    }

    /// The value of `group.name` as a float (0 when unknown).
    pub fn f(&self, full: &str) -> f64 {
        self.get(full).map_or(0.0, |v| v.as_f64())
    }

    /// Sets `group.name` from firmware code (not a CRTP write).
    pub fn set(&mut self, full: &str, x: f64) {
        if let Some(k) = self.id(full) {
            let kind = self.params[k].value.kind();
            self.params[k].value = Value::from_f64(kind, x);
        }
    }

    /// The TOC's CRC.
    pub fn crc(&self) -> u32 {
        self.crc
    }

    /// Answers one packet on port 2.
    pub fn handle(&mut self, channel: u8, payload: &[u8]) -> Handled {
        let id_of = |b: &[u8]| b.get(..2).map(|b| u16::from_le_bytes([b[0], b[1]]));
        match channel {
            0 => reply(self.toc(payload)),
            1 => {
                let Some(id) = id_of(payload) else {
                    return reply(None);
                };
                let mut w = Writer::new(port::PARAM, 1).u16(id);
                w = match self.params.get(id as usize) {
                    Some(p) => {
                        let mut v = Vec::new();
                        p.value.encode(&mut v);
                        w.u8(0).bytes(&v)
                    }
                    None => w.u8(ENOENT),
                };
                reply(Some(w.build()))
            }
            2 => {
                let Some(id) = id_of(payload) else {
                    return reply(None);
                };
                let Some(p) = self.params.get_mut(id as usize) else {
                    return reply(Some(Writer::new(port::PARAM, 2).u16(id).u8(ENOENT).build()));
                };
                if p.flags & READ_ONLY != 0 {
                    return reply(None);
                }
                match Value::decode(p.value.kind(), &payload[2..]) {
                    Some(v) => {
                        p.value = v;
                        Handled {
                            reply: Packet::new(port::PARAM, 2, payload).ok(),
                            written: Some(format!("{}.{}", p.group, p.name)),
                        }
                    }
                    // The firmware copies whatever follows; a short write is taken as is
                    // with the missing bytes unchanged: the simulator just echoes it.
                    None => reply(Packet::new(port::PARAM, 2, payload).ok()),
                }
            }
            3 => self.misc(payload),
            _ => reply(None),
        }
    }

    fn toc(&self, payload: &[u8]) -> Option<Packet> {
        match payload.first()? {
            3 => Some(
                Writer::new(port::PARAM, 0)
                    .u8(3)
                    .u16(self.params.len() as u16)
                    .u32(self.crc)
                    .build(),
            ),
            2 => {
                let item = match payload.get(1..3) {
                    Some(b) => {
                        let id = u16::from_le_bytes([b[0], b[1]]);
                        match self.params.get(id as usize) {
                            Some(p) => toc::item_reply(id, p.type_byte(), p.group, p.name),
                            None => vec![2],
                        }
                    }
                    None => vec![2],
                };
                Packet::new(port::PARAM, 0, &item).ok()
            }
            _ => None,
        }
    }

    fn misc(&mut self, payload: &[u8]) -> Handled {
        let Some(&cmd) = payload.first() else {
            return reply(None);
        };
        let id = payload.get(1..3).map(|b| u16::from_le_bytes([b[0], b[1]]));
        let param = id.and_then(|i| self.params.get(i as usize).cloned());
        let head = |w: Writer| match id {
            Some(i) => w.u8(cmd).u16(i),
            None => w.u8(cmd),
        };
        let w = Writer::new(port::PARAM, 3);
        let value_bytes = |v: &Value| {
            let mut b = Vec::new();
            v.encode(&mut b);
            b
        };
        let out = match cmd {
            0 => return self.set_by_name(payload),
            2 => match &param {
                Some(p) if p.flags & EXTENDED != 0 => head(w).u8(1),
                _ => head(w).u8(ENOENT),
            },
            7 => match &param {
                Some(p) if p.flags & EXTENDED != 0 => head(w).u8(0).u8(1),
                _ => head(w).u8(ENOENT),
            },
            3 => match (id, &param) {
                (Some(i), Some(p)) if p.flags & EXTENDED != 0 => {
                    self.params[i as usize].stored = Some(p.value);
                    head(w).u8(0)
                }
                _ => head(w).u8(ENOENT),
            },
            4 => match &param {
                Some(p) if p.flags & EXTENDED != 0 => {
                    let w = head(w)
                        .u8(u8::from(p.stored.is_some()))
                        .bytes(&value_bytes(&p.default));
                    match &p.stored {
                        Some(s) => w.bytes(&value_bytes(s)),
                        None => w,
                    }
                }
                _ => head(w).u8(ENOENT),
            },
            5 => match (id, &param) {
                (Some(i), Some(p)) if p.flags & EXTENDED != 0 => {
                    self.params[i as usize].stored = None;
                    head(w).u8(0)
                }
                _ => head(w).u8(ENOENT),
            },
            6 => match &param {
                Some(p) if p.flags & READ_ONLY == 0 => head(w).bytes(&value_bytes(&p.default)),
                _ => head(w).u8(ENOENT),
            },
            8 => match &param {
                Some(p) if p.flags & READ_ONLY == 0 => {
                    head(w).u8(0).bytes(&value_bytes(&p.default))
                }
                _ => head(w).u8(ENOENT),
            },
            _ => return reply(None),
        };
        reply(Some(out.build()))
    }

    /// MISC 0: `[0, group\0, name\0, type, value]` -> `[0, group\0, name\0, err]`.
    fn set_by_name(&mut self, payload: &[u8]) -> Handled {
        let body = &payload[1..];
        let mut parts = body.splitn(3, |&b| b == 0);
        let (Some(g), Some(n), Some(rest)) = (parts.next(), parts.next(), parts.next()) else {
            return reply(None);
        };
        let head_len = 1 + g.len() + 1 + n.len() + 1;
        let mut w = Writer::new(port::PARAM, 3).bytes(&payload[..head_len]);
        let (gs, ns) = (String::from_utf8_lossy(g), String::from_utf8_lossy(n));
        let full = format!("{gs}.{ns}");
        let Some(k) = self.id(&full) else {
            return reply(Some(w.u8(ENOENT).build()));
        };
        let p = &mut self.params[k];
        let err = match rest.split_first() {
            Some((&t, value)) if t == p.value.kind().param_code() => {
                if p.flags & READ_ONLY != 0 {
                    EACCES
                } else if let Some(v) = Value::decode(p.value.kind(), value) {
                    p.value = v;
                    w = w.u8(0);
                    return Handled {
                        reply: Some(w.build()),
                        written: Some(full),
                    };
                } else {
                    EINVAL
                }
            }
            _ => EINVAL,
        };
        reply(Some(w.u8(err).build()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Params {
        Params::new(default_params(0xE7E7E7E701))
    }

    #[test]
    fn the_stock_firmware_toc() {
        // crazyflie-firmware 2026.08, cf2_defconfig: 334 parameters in 52 groups (deck.bcZRanger,
        // the discontinued Z-ranger v1, is off by default).
        let all = default_params(0xE7E7E7E701);
        assert_eq!(all.len(), 334);
        let groups: std::collections::HashSet<_> = all.iter().map(|p| p.group).collect();
        assert_eq!(groups.len(), 52);
        let p = params();
        let core = toc::CORE;
        for (full, value, flags) in [
            ("commander.enHighLevel", Value::U8(0), core),
            ("stabilizer.controller", Value::U8(1), core),
            ("pm.lowVoltage", Value::F32(3.2), core | EXTENDED),
            ("supervisor.tmblChckEn", Value::U8(1), EXTENDED),
            ("deck.bcFlow2", Value::U8(0), core | READ_ONLY),
            ("deck.bcOA", Value::U8(0), READ_ONLY),
            ("firmware.revision1", Value::U16(0), core | READ_ONLY),
            ("flightmode.stabModeYaw", Value::U8(0), core),
            ("pid_rate.roll_kp", Value::F32(250.0), EXTENDED),
            ("posCtlPid.thrustBase", Value::U16(38000), EXTENDED),
            ("powerDist.idleThrust", Value::U32(7000), core | EXTENDED),
            ("kalman.pNAcc_z", Value::F32(1.0), core | EXTENDED),
            ("ring.effect", Value::U8(6), core | EXTENDED),
            ("lighthouse.method", Value::U8(0), core),
            ("system.selftestPassed", Value::I8(0), core | READ_ONLY),
        ] {
            let k = p.id(full).unwrap_or_else(|| panic!("no {full}"));
            assert_eq!(
                (p.params[k].value, p.params[k].flags),
                (value, flags),
                "{full}"
            );
        }
    }

    #[test]
    fn read_write_and_read_only() {
        let mut p = params();
        let id = p.id("hlCommander.vtoff").unwrap() as u16;
        let [a, b] = id.to_le_bytes();
        let r = p.handle(1, &[a, b]).reply.unwrap();
        assert_eq!(r.payload()[..3], [a, b, 0]);
        assert_eq!(r.payload()[3..], 0.5f32.to_le_bytes());
        let mut w = vec![a, b];
        w.extend(0.8f32.to_le_bytes());
        let h = p.handle(2, &w);
        assert_eq!(
            h.reply.unwrap().payload(),
            &w[..],
            "a write is echoed whole"
        );
        assert_eq!(h.written.as_deref(), Some("hlCommander.vtoff"));
        assert_eq!(p.get("hlCommander.vtoff"), Some(Value::F32(0.8)));
        let ro = (p.id("firmware.modified").unwrap() as u16).to_le_bytes();
        assert_eq!(
            p.handle(2, &[ro[0], ro[1], 1]).reply,
            None,
            "read-only: no answer"
        );
        assert_eq!(
            p.handle(1, &[0xFF, 0x7F]).reply.unwrap().payload(),
            &[0xFF, 0x7F, ENOENT]
        );
    }

    #[test]
    fn toc_type_bytes_carry_flags() {
        let p = params();
        let id = p.id("supervisor.tmblChckEn").unwrap() as u16;
        let item = p.toc(&[2, id as u8, (id >> 8) as u8]).unwrap();
        assert_eq!(item.payload()[3], 0x18, "persistent uint8");
        let info = p.toc(&[3]).unwrap();
        assert_eq!(info.payload().len(), 7);
        assert_ne!(p.crc(), super::super::telemetry::log_crc());
    }

    #[test]
    fn misc_commands() {
        let mut p = params();
        let id = (p.id("pm.lowVoltage").unwrap() as u16).to_le_bytes();
        assert_eq!(
            p.handle(3, &[7, id[0], id[1]]).reply.unwrap().payload(),
            &[7, id[0], id[1], 0, 1]
        );
        let st = p.handle(3, &[4, id[0], id[1]]).reply.unwrap();
        assert_eq!(st.payload()[3], 0, "not stored");
        assert_eq!(
            p.handle(3, &[3, id[0], id[1]]).reply.unwrap().payload()[3],
            0
        );
        assert_eq!(
            p.handle(3, &[4, id[0], id[1]])
                .reply
                .unwrap()
                .payload()
                .len(),
            4 + 8
        );
        let mut by_name = vec![0];
        by_name.extend(b"stabilizer\0controller\0");
        by_name.extend([0x08, 2]);
        let h = p.handle(3, &by_name);
        assert_eq!(h.written.as_deref(), Some("stabilizer.controller"));
        assert_eq!(*h.reply.unwrap().payload().last().unwrap(), 0);
        assert_eq!(p.get("stabilizer.controller"), Some(Value::U8(2)));
        assert_eq!(p.handle(3, &[99]).reply, None);
    }
}
