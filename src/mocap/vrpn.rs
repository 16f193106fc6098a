//! VRPN's wire protocol, sans I/O: the magic cookie each side sends first, the framing of
//! its messages (on a TCP stream and in UDP datagrams), the system messages that name the
//! peer's senders and types and give its UDP port, the UDP "lob" request a client sends to
//! be called back, and the tracker's position-and-orientation report. Vicon Tracker and
//! OptiTrack Motive both serve their bodies over VRPN, one sender per body.
//!
//! Facts from VRPN 07.38 (`vrpn_Connection.C`, `vrpn_Connection.h`, `vrpn_Tracker.C`):
//! - the cookie is 24 bytes, `vrpn: ver. 07.38`, two spaces, the remote log mode as a digit,
//!   NUL padding; peers compare it up to the last `.` (another minor version only warns);
//! - a message is a 24-byte header (length, seconds, microseconds, sender, type as big-endian
//!   u32/i32, then a sequence number no one reads) and its payload padded to 8 bytes; the
//!   length counts the header and the payload without its padding;
//! - system messages have negative types: -1 sender description, -2 type description (both
//!   `u32 BE strlen + 1`, the name, NUL; the sender field is the id described), -3 UDP
//!   description (the sender field is the port, the payload the host, NUL), -4 log
//!   description, -5 disconnect; a description's payload is at most 100 bytes (`vrpn_CNAME`);
//! - a tracker report (`vrpn_Tracker Pos_Quat`) is 64 bytes, big-endian: sensor i32, a pad
//!   i32, position 3 x f64, quaternion 4 x f64 in the order x, y, z, w.
//!
//! Pure: bytes in, messages out, and back; no socket, no clock (times are passed in).

use thiserror::Error;

/// VRPN's default port, TCP and UDP (`vrpn_DEFAULT_LISTEN_PORT_NO`).
pub const DEFAULT_PORT: u16 = 3883;
/// The magic string of the cookie (VRPN 07.38).
pub const MAGIC: &str = "vrpn: ver. 07.38";
/// Bytes of a cookie.
pub const COOKIE_LEN: usize = 24;
/// Bytes of a message header (five words and a sequence number).
pub const HEADER_LEN: usize = 24;
/// Payloads are padded to a multiple of this.
const ALIGN: usize = 8;
/// The largest message a peer's TCP buffer takes (`vrpn_CONNECTION_TCP_BUFLEN`).
pub const MAX_MESSAGE: usize = 64_000;
/// The largest description payload (`vrpn_CNAME`, 100 bytes, length word included).
const MAX_DESCRIPTION: usize = 100;
/// The type name of a tracker's position-and-orientation report.
pub const POS_QUAT: &str = "vrpn_Tracker Pos_Quat";
/// Bytes of a tracker report.
pub const POS_QUAT_LEN: usize = 64;

/// Message types of the connection itself.
pub mod system {
    /// Names one of the sender's senders (the header's sender field is its id).
    pub const SENDER_DESCRIPTION: i32 = -1;
    /// Names one of the sender's message types.
    pub const TYPE_DESCRIPTION: i32 = -2;
    /// Where to send UDP (the sender field is the port).
    pub const UDP_DESCRIPTION: i32 = -3;
    /// Remote logging instructions.
    pub const LOG_DESCRIPTION: i32 = -4;
    /// The peer is going away.
    pub const DISCONNECT: i32 = -5;
}

/// What went wrong with VRPN bytes.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VrpnError {
    /// The first 24 bytes are not a VRPN cookie of a compatible major version.
    #[error("VRPN: not a VRPN 07 cookie: {got:?}")]
    BadCookie {
        /// What came, as text.
        got: String,
    },
    /// The cookie's remote log mode is not a digit 0-3.
    #[error("VRPN: the cookie's remote log mode {mode:?} is not 0-3")]
    BadLogMode {
        /// The byte found.
        mode: char,
    },
    /// A header's length is shorter than the header.
    #[error("VRPN: a message of length {len} is shorter than its {HEADER_LEN}-byte header")]
    ShortLength {
        /// The length field.
        len: u32,
    },
    /// A message longer than a peer takes.
    #[error("VRPN: a message of {len} bytes is longer than the {MAX_MESSAGE} a peer takes")]
    TooLong {
        /// Its length.
        len: usize,
    },
    /// A datagram ends inside a message.
    #[error("VRPN: the datagram ends inside a message ({need} bytes needed, {have} left)")]
    Truncated {
        /// Bytes the message needs.
        need: usize,
        /// Bytes left in the datagram.
        have: usize,
    },
    /// A system message's payload is not what its type says.
    #[error("VRPN: a {what} of {len} bytes is malformed")]
    BadDescription {
        /// Which system message.
        what: &'static str,
        /// Its payload length.
        len: usize,
    },
    /// A name that does not fit a description.
    #[error("VRPN: the name {name:?} is {len} bytes, longer than the 95 a description holds")]
    NameTooLong {
        /// The name.
        name: String,
        /// Its length in bytes.
        len: usize,
    },
    /// A tracker report of the wrong size.
    #[error("VRPN: a tracker report of {len} bytes (a {POS_QUAT} is {POS_QUAT_LEN})")]
    BadReport {
        /// Its payload length.
        len: usize,
    },
    /// A UDP connection request that is not `<host> <port>`.
    #[error("VRPN: a connection request {got:?} is not \"<host> <port>\" with port >= 1024")]
    BadRequest {
        /// What came, as text.
        got: String,
    },
}

/// How a peer's cookie compares with ours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CookieMatch {
    /// The same version.
    Exact,
    /// Another minor version (VRPN goes on, with a note).
    MinorDiffers,
}

/// Our cookie, with the remote log mode we ask of the peer (0: none).
pub fn cookie(log_mode: u8) -> [u8; COOKIE_LEN] {
    let mut c = [0u8; COOKIE_LEN];
    c[..MAGIC.len()].copy_from_slice(MAGIC.as_bytes());
    c[MAGIC.len()] = b' ';
    c[MAGIC.len() + 1] = b' ';
    c[MAGIC.len() + 2] = b'0' + log_mode.min(3);
    c
}

/// Checks a peer's cookie as VRPN does: equal up to the last `.` of the magic string; and
/// returns the remote log mode it asks of us.
pub fn check_cookie(c: &[u8; COOKIE_LEN]) -> Result<(CookieMatch, u8), VrpnError> {
    let got = || {
        let end = c.iter().position(|&b| b == 0).unwrap_or(COOKIE_LEN);
        String::from_utf8_lossy(&c[..end]).into_owned()
    };
    let major = MAGIC.rfind('.').map_or(MAGIC.len(), |i| i + 1);
    if c[..major] != MAGIC.as_bytes()[..major] {
        return Err(VrpnError::BadCookie { got: got() });
    }
    let mode = c[MAGIC.len() + 2];
    if !(b'0'..=b'3').contains(&mode) {
        return Err(VrpnError::BadLogMode {
            mode: char::from(mode),
        });
    }
    let exact = c[..MAGIC.len()] == *MAGIC.as_bytes();
    let m = if exact {
        CookieMatch::Exact
    } else {
        CookieMatch::MinorDiffers
    };
    Ok((m, mode - b'0'))
}

/// A message's time, as the sender's `gettimeofday`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stamp {
    /// Seconds.
    pub sec: u32,
    /// Microseconds.
    pub usec: u32,
}

impl Stamp {
    /// From seconds (negative and non-finite as zero; microseconds rounded down).
    pub fn from_secs(t: f64) -> Stamp {
        let t = if t.is_finite() { t.max(0.0) } else { 0.0 };
        let sec = t.floor().min(u32::MAX as f64);
        Stamp {
            sec: sec as u32,
            usec: (((t - sec) * 1e6) as u32).min(999_999),
        }
    }

    /// In seconds.
    pub fn secs(&self) -> f64 {
        self.sec as f64 + self.usec as f64 * 1e-6
    }
}

/// One message, its payload borrowed from the bytes it was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Message<'a> {
    /// When the sender made it.
    pub time: Stamp,
    /// The sender's id (the sender's own numbering; for a UDP description, the port).
    pub sender: i32,
    /// The type's id (the sender's numbering; negative: a system message).
    pub kind: i32,
    /// The payload, without its padding.
    pub payload: &'a [u8],
}

fn padded(len: usize) -> usize {
    len.div_ceil(ALIGN) * ALIGN
}

/// Appends `m` to `out` as VRPN frames it: the header (sequence number `seq`), the
/// payload, its padding.
pub fn encode(m: &Message<'_>, seq: u32, out: &mut Vec<u8>) -> Result<(), VrpnError> {
    let total = HEADER_LEN + m.payload.len();
    if HEADER_LEN + padded(m.payload.len()) > MAX_MESSAGE {
        return Err(VrpnError::TooLong { len: total });
    }
    for word in [
        total as u32,
        m.time.sec,
        m.time.usec,
        m.sender as u32,
        m.kind as u32,
        seq,
    ] {
        out.extend_from_slice(&word.to_be_bytes());
    }
    out.extend_from_slice(m.payload);
    out.resize(out.len() + padded(m.payload.len()) - m.payload.len(), 0);
    Ok(())
}

/// Reads one message from the start of `buf`: the message and the bytes it took (padding
/// included), or None if `buf` does not hold all of it yet (a TCP stream: read more).
pub fn decode(buf: &[u8]) -> Result<Option<(Message<'_>, usize)>, VrpnError> {
    if buf.len() < HEADER_LEN {
        return Ok(None);
    }
    let word =
        |i: usize| u32::from_be_bytes([buf[4 * i], buf[4 * i + 1], buf[4 * i + 2], buf[4 * i + 3]]);
    let took = extent(buf)?;
    let payload_len = word(0) as usize - HEADER_LEN;
    if buf.len() < took {
        return Ok(None);
    }
    let m = Message {
        time: Stamp {
            sec: word(1),
            usec: word(2),
        },
        sender: word(3) as i32,
        kind: word(4) as i32,
        payload: &buf[HEADER_LEN..HEADER_LEN + payload_len],
    };
    Ok(Some((m, took)))
}

/// The bytes the message whose header starts `buf` (at least [`HEADER_LEN`] of it) takes,
/// padding included, from its length field.
fn extent(buf: &[u8]) -> Result<usize, VrpnError> {
    let len = u32::from_be_bytes([buf[0], buf[1], buf[2], buf[3]]);
    if (len as usize) < HEADER_LEN {
        return Err(VrpnError::ShortLength { len });
    }
    // Before any arithmetic on it (a 32-bit usize would overflow near u32::MAX).
    if len as u64 > MAX_MESSAGE as u64 {
        return Err(VrpnError::TooLong { len: len as usize });
    }
    Ok(HEADER_LEN + padded(len as usize - HEADER_LEN))
}

/// Every message of one UDP datagram (VRPN packs several into one), or the first error.
pub fn datagram(buf: &[u8]) -> Result<Vec<Message<'_>>, VrpnError> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < buf.len() {
        match decode(&buf[at..])? {
            Some((m, took)) => {
                out.push(m);
                at += took;
            }
            None => {
                let need = if buf.len() - at < HEADER_LEN {
                    HEADER_LEN
                } else {
                    extent(&buf[at..])?
                };
                return Err(VrpnError::Truncated {
                    need,
                    have: buf.len() - at,
                });
            }
        }
    }
    Ok(out)
}

/// A system message, read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum System {
    /// The peer's sender `id` is called `name`.
    Sender {
        /// Its id.
        id: i32,
        /// Its name.
        name: String,
    },
    /// The peer's type `id` is called `name`.
    Type {
        /// Its id.
        id: i32,
        /// Its name.
        name: String,
    },
    /// Send UDP to `host`:`port`.
    Udp {
        /// The host, as the peer wrote it (an address).
        host: String,
        /// The port.
        port: u16,
    },
    /// Remote logging instructions (not followed: nothing is logged on a peer's behalf).
    Log,
    /// The peer is going away.
    Disconnect,
}

/// Reads `m` as a system message: None if it is a user message (a type >= 0) or a system
/// type VRPN does not define.
pub fn read_system(m: &Message<'_>) -> Result<Option<System>, VrpnError> {
    let name = |what: &'static str| -> Result<String, VrpnError> {
        let bad = VrpnError::BadDescription {
            what,
            len: m.payload.len(),
        };
        if m.payload.len() < 4 || m.payload.len() > MAX_DESCRIPTION {
            return Err(bad);
        }
        let n =
            u32::from_be_bytes([m.payload[0], m.payload[1], m.payload[2], m.payload[3]]) as usize;
        if n > MAX_DESCRIPTION {
            return Err(bad);
        }
        let text = m.payload.get(4..4 + n.saturating_sub(1)).ok_or(bad)?;
        Ok(String::from_utf8_lossy(text).into_owned())
    };
    Ok(Some(match m.kind {
        system::SENDER_DESCRIPTION => System::Sender {
            id: m.sender,
            name: name("sender description")?,
        },
        system::TYPE_DESCRIPTION => System::Type {
            id: m.sender,
            name: name("type description")?,
        },
        system::UDP_DESCRIPTION => {
            let end = m
                .payload
                .iter()
                .position(|&b| b == 0)
                .unwrap_or(m.payload.len());
            let port = u16::try_from(m.sender).map_err(|_| VrpnError::BadDescription {
                what: "UDP description",
                len: m.payload.len(),
            })?;
            System::Udp {
                host: String::from_utf8_lossy(&m.payload[..end]).into_owned(),
                port,
            }
        }
        system::LOG_DESCRIPTION => System::Log,
        system::DISCONNECT => System::Disconnect,
        _ => return Ok(None),
    }))
}

/// The payload of a sender or type description of `name`.
pub fn description(name: &str) -> Result<Vec<u8>, VrpnError> {
    let n = name.len() + 1;
    if 4 + n > MAX_DESCRIPTION || name.contains('\0') {
        return Err(VrpnError::NameTooLong {
            name: name.into(),
            len: name.len(),
        });
    }
    let mut p = Vec::with_capacity(4 + n);
    p.extend_from_slice(&(n as u32).to_be_bytes());
    p.extend_from_slice(name.as_bytes());
    p.push(0);
    Ok(p)
}

/// The payload of a UDP description: the host to send to, NUL (the port goes in the
/// message's sender field).
pub fn udp_description(host: &str) -> Vec<u8> {
    let mut p = host.as_bytes().to_vec();
    p.push(0);
    p
}

/// The datagram a client in "lob" mode sends to the server's port: where the server is to
/// connect back by TCP, `"<host> <port>"` and NUL.
pub fn lob_request(host: &str, port: u16) -> Vec<u8> {
    let mut p = format!("{host} {port}").into_bytes();
    p.push(0);
    p
}

/// Reads a lob request as the server does: a host of letters, digits and dots (at most 199
/// characters), a space, a port of at least 1024.
pub fn read_lob_request(datagram: &[u8]) -> Result<(String, u16), VrpnError> {
    let end = datagram
        .iter()
        .position(|&b| b == 0)
        .unwrap_or(datagram.len());
    let text = String::from_utf8_lossy(&datagram[..end.min(199)]).into_owned();
    let bad = || VrpnError::BadRequest { got: text.clone() };
    let mut words = text.split_whitespace();
    let (Some(host), Some(port)) = (words.next(), words.next()) else {
        return Err(bad());
    };
    let host_ok = !host.is_empty() && host.chars().all(|c| c.is_ascii_alphanumeric() || c == '.');
    let port = port.parse::<u16>().ok().filter(|&p| p >= 1024);
    match port {
        Some(port) if host_ok => Ok((host.to_string(), port)),
        _ => Err(bad()),
    }
}

/// A tracker report: where one sensor of a body is and how it is turned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosQuat {
    /// The sensor (0 for a rigid body; libmotioncapture ignores it).
    pub sensor: i32,
    /// Position, in the server's units and frame (metres for Vicon and Motive).
    pub p: [f64; 3],
    /// Orientation, x, y, z, w.
    pub q: [f64; 4],
}

impl PosQuat {
    /// The 64-byte payload.
    pub fn encode(&self) -> [u8; POS_QUAT_LEN] {
        let mut b = [0u8; POS_QUAT_LEN];
        b[0..4].copy_from_slice(&self.sensor.to_be_bytes());
        b[4..8].copy_from_slice(&self.sensor.to_be_bytes());
        for (i, v) in self.p.iter().chain(&self.q).enumerate() {
            b[8 + 8 * i..16 + 8 * i].copy_from_slice(&v.to_be_bytes());
        }
        b
    }

    /// Reads a report's payload.
    pub fn decode(payload: &[u8]) -> Result<PosQuat, VrpnError> {
        if payload.len() != POS_QUAT_LEN {
            return Err(VrpnError::BadReport { len: payload.len() });
        }
        let f = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&payload[8 + 8 * i..16 + 8 * i]);
            f64::from_be_bytes(w)
        };
        Ok(PosQuat {
            sensor: i32::from_be_bytes([payload[0], payload[1], payload[2], payload[3]]),
            p: [f(0), f(1), f(2)],
            q: [f(3), f(4), f(5), f(6)],
        })
    }
}

/// The names a peer gave its senders and types, to read its user messages by.
#[derive(Debug, Clone, Default)]
pub struct Names {
    senders: std::collections::BTreeMap<i32, String>,
    types: std::collections::BTreeMap<i32, String>,
}

impl Names {
    /// Learns from a system message (the others change nothing).
    pub fn learn(&mut self, s: &System) {
        match s {
            System::Sender { id, name } => {
                self.senders.insert(*id, name.clone());
            }
            System::Type { id, name } => {
                self.types.insert(*id, name.clone());
            }
            _ => {}
        }
    }

    /// The peer's name for its sender `id`.
    pub fn sender(&self, id: i32) -> Option<&str> {
        self.senders.get(&id).map(String::as_str)
    }

    /// The peer's name for its type `id`.
    pub fn kind(&self, id: i32) -> Option<&str> {
        self.types.get(&id).map(String::as_str)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_cookie_is_vrpn_0738_with_log_mode_zero_and_nul_padding() {
        let c = cookie(0);
        assert_eq!(&c[..19], b"vrpn: ver. 07.38  0");
        assert_eq!(&c[19..], [0u8; 5]);
        assert_eq!(check_cookie(&c), Ok((CookieMatch::Exact, 0)));
        let mut minor = c;
        minor[15] = b'9';
        assert_eq!(check_cookie(&minor), Ok((CookieMatch::MinorDiffers, 0)));
        let mut major = c;
        major[12] = b'8';
        assert!(
            matches!(check_cookie(&major), Err(VrpnError::BadCookie { got }) if got.starts_with("vrpn: ver. 08"))
        );
        let mut mode = c;
        mode[18] = b'7';
        assert_eq!(
            check_cookie(&mode),
            Err(VrpnError::BadLogMode { mode: '7' })
        );
    }

    #[test]
    fn a_sender_description_has_these_exact_bytes() {
        let payload = description("cf1").unwrap();
        assert_eq!(payload, [0, 0, 0, 4, b'c', b'f', b'1', 0]);
        let m = Message {
            time: Stamp { sec: 1, usec: 2 },
            sender: 3,
            kind: system::SENDER_DESCRIPTION,
            payload: &payload,
        };
        let mut out = Vec::new();
        encode(&m, 9, &mut out).unwrap();
        let mut want = Vec::new();
        for w in [32u32, 1, 2, 3, u32::MAX, 9] {
            want.extend_from_slice(&w.to_be_bytes());
        }
        want.extend_from_slice(&payload);
        assert_eq!(out, want, "length 24 + 8, no padding needed");
        let (read, took) = decode(&out).unwrap().unwrap();
        assert_eq!((read, took), (m, 32));
        assert_eq!(
            read_system(&read),
            Ok(Some(System::Sender {
                id: 3,
                name: "cf1".into()
            }))
        );
    }

    #[test]
    fn a_payload_is_padded_to_eight_and_the_length_leaves_the_padding_out() {
        let payload = udp_description("127.0.0.1");
        assert_eq!(payload.len(), 10);
        let m = Message {
            time: Stamp::default(),
            sender: 4000,
            kind: system::UDP_DESCRIPTION,
            payload: &payload,
        };
        let mut out = Vec::new();
        encode(&m, 0, &mut out).unwrap();
        assert_eq!(out.len(), 24 + 16);
        assert_eq!(&out[..4], &34u32.to_be_bytes());
        assert_eq!(&out[34..], [0u8; 6]);
        // Incomplete on a stream: more is needed, nothing is wrong.
        assert_eq!(decode(&out[..39]), Ok(None));
        let (read, took) = decode(&out).unwrap().unwrap();
        assert_eq!(took, 40);
        assert_eq!(
            read_system(&read),
            Ok(Some(System::Udp {
                host: "127.0.0.1".into(),
                port: 4000
            }))
        );
    }

    #[test]
    fn a_tracker_report_is_64_big_endian_bytes_x_y_z_w() {
        let r = PosQuat {
            sensor: 0,
            p: [1.0, -2.5, 0.25],
            q: [0.0, 0.0, 0.0, 1.0],
        };
        let b = r.encode();
        assert_eq!(&b[..8], &[0u8; 8]);
        assert_eq!(&b[8..16], &1.0f64.to_be_bytes());
        assert_eq!(&b[56..64], &1.0f64.to_be_bytes(), "w last");
        assert_eq!(PosQuat::decode(&b), Ok(r));
        assert_eq!(
            PosQuat::decode(&b[..63]),
            Err(VrpnError::BadReport { len: 63 })
        );
    }

    #[test]
    fn a_datagram_holds_several_messages_and_a_cut_one_is_an_error() {
        let mut out = Vec::new();
        let report = PosQuat {
            sensor: 0,
            p: [0.1, 0.2, 0.3],
            q: [0.0, 0.0, 0.0, 1.0],
        }
        .encode();
        for sender in [0, 1] {
            let m = Message {
                time: Stamp::from_secs(12.5),
                sender,
                kind: 7,
                payload: &report,
            };
            encode(&m, 0, &mut out).unwrap();
        }
        let all = datagram(&out).unwrap();
        assert_eq!(all.len(), 2);
        assert_eq!(all[1].sender, 1);
        assert_eq!(
            all[0].time,
            Stamp {
                sec: 12,
                usec: 500_000
            }
        );
        assert_eq!(
            datagram(&out[..out.len() - 1]),
            Err(VrpnError::Truncated { need: 88, have: 87 })
        );
    }

    #[test]
    fn bad_lengths_and_names_are_refused() {
        let mut out = Vec::new();
        for w in [10u32, 0, 0, 0, 0, 0] {
            out.extend_from_slice(&w.to_be_bytes());
        }
        assert_eq!(decode(&out), Err(VrpnError::ShortLength { len: 10 }));
        out[..4].copy_from_slice(&1_000_000u32.to_be_bytes());
        assert_eq!(decode(&out), Err(VrpnError::TooLong { len: 1_000_000 }));
        assert!(matches!(
            description(&"x".repeat(96)),
            Err(VrpnError::NameTooLong { len: 96, .. })
        ));
        assert!(description(&"x".repeat(95)).is_ok());
        // A description whose length word says more than it holds.
        let m = Message {
            time: Stamp::default(),
            sender: 0,
            kind: system::TYPE_DESCRIPTION,
            payload: &[0, 0, 0, 50, b'a', 0],
        };
        assert_eq!(
            read_system(&m),
            Err(VrpnError::BadDescription {
                what: "type description",
                len: 6
            })
        );
    }

    #[test]
    fn a_lob_request_is_read_as_the_server_reads_it() {
        assert_eq!(
            read_lob_request(&lob_request("127.0.0.1", 40000)),
            Ok(("127.0.0.1".into(), 40000))
        );
        for bad in [
            &b"127.0.0.1 80\0"[..],
            b"127.0.0.1\0",
            b"local-host 4000\0",
            b"",
            b"\xff\xfe 5000",
        ] {
            assert!(
                matches!(read_lob_request(bad), Err(VrpnError::BadRequest { .. })),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn names_map_the_peers_ids() {
        let mut n = Names::default();
        n.learn(&System::Sender {
            id: 2,
            name: "cf2".into(),
        });
        n.learn(&System::Type {
            id: 5,
            name: POS_QUAT.into(),
        });
        n.learn(&System::Disconnect);
        assert_eq!(n.sender(2), Some("cf2"));
        assert_eq!(n.kind(5), Some(POS_QUAT));
        assert_eq!(n.sender(5), None);
    }

    proptest! {
        #[test]
        fn messages_round_trip(
            sec in any::<u32>(), usec in 0u32..1_000_000, sender in any::<i32>(), kind in any::<i32>(),
            payload in prop::collection::vec(any::<u8>(), 0..300), seq in any::<u32>(),
        ) {
            let m = Message { time: Stamp { sec, usec }, sender, kind, payload: &payload };
            let mut out = Vec::new();
            encode(&m, seq, &mut out).unwrap();
            prop_assert_eq!(out.len() % 8, 0);
            let (read, took) = decode(&out).unwrap().unwrap();
            prop_assert_eq!(read, m);
            prop_assert_eq!(took, out.len());
        }

        #[test]
        fn any_bytes_decode_or_fail_without_a_panic(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
            if let Ok(all) = datagram(&bytes) {
                for m in all {
                    let _ = read_system(&m);
                    let _ = PosQuat::decode(m.payload);
                }
            }
            let _ = read_lob_request(&bytes);
            if bytes.len() >= COOKIE_LEN {
                let mut c = [0u8; COOKIE_LEN];
                c.copy_from_slice(&bytes[..COOKIE_LEN]);
                let _ = check_cookie(&c);
            }
        }
    }
}
