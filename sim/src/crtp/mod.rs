//! CRTP, the Crazy RealTime Protocol: packets and the pure codecs of every port the virtual
//! Crazyflie answers. Decoders take byte slices and return a value or a [`CrtpError`]; they
//! never panic, whatever the bytes. Multi-byte fields are little-endian and packed.

pub mod hlc;
pub mod quaternion;
pub mod setpoint;
pub mod wire;

use std::fmt;

/// Largest CRTP payload, bytes (the header byte is not counted).
pub const MAX_PAYLOAD: usize = 30;

/// The CRTP ports the firmware serves.
pub mod port {
    /// Console text.
    pub const CONSOLE: u8 = 0;
    /// Parameters.
    pub const PARAM: u8 = 2;
    /// Setpoints (legacy RPYT on channel 0).
    pub const COMMANDER: u8 = 3;
    /// Memory subsystem.
    pub const MEM: u8 = 4;
    /// Logging.
    pub const LOG: u8 = 5;
    /// Localization (external position, emergency stop).
    pub const LOCALIZATION: u8 = 6;
    /// Generic setpoints (channel 0) and setpoint meta commands (channel 1).
    pub const GENERIC_SETPOINT: u8 = 7;
    /// High-level commander.
    pub const HIGH_LEVEL_COMMANDER: u8 = 8;
    /// Supervisor.
    pub const SUPERVISOR: u8 = 9;
    /// Platform (protocol and firmware version).
    pub const PLATFORM: u8 = 13;
    /// Link service (echo, source, sink).
    pub const LINK: u8 = 15;
}

/// Why bytes are not a packet the firmware understands.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CrtpError {
    /// No header byte.
    #[error("empty packet")]
    Empty,
    /// More than 30 payload bytes.
    #[error("payload of {len} bytes is over the 30-byte limit")]
    TooLong {
        /// Payload length.
        len: usize,
    },
    /// A payload shorter than its command needs.
    #[error("{what}: needs {need} bytes, got {got}")]
    Short {
        /// What was being decoded.
        what: &'static str,
        /// Bytes needed.
        need: usize,
        /// Bytes present.
        got: usize,
    },
    /// A command or type byte the firmware does not know.
    #[error("{what}: unknown code {code}")]
    Unknown {
        /// What was being decoded.
        what: &'static str,
        /// The code.
        code: u8,
    },
}

/// One CRTP packet: port, channel and up to 30 bytes of payload, stored inline (no allocation).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Packet {
    port: u8,
    channel: u8,
    len: u8,
    data: [u8; MAX_PAYLOAD],
}

impl Packet {
    /// A packet to `port`/`channel` with `payload`; payloads longer than 30 bytes are refused.
    pub fn new(port: u8, channel: u8, payload: &[u8]) -> Result<Packet, CrtpError> {
        if payload.len() > MAX_PAYLOAD {
            return Err(CrtpError::TooLong { len: payload.len() });
        }
        let mut data = [0; MAX_PAYLOAD];
        data[..payload.len()].copy_from_slice(payload);
        Ok(Packet {
            port: port & 0x0F,
            channel: channel & 0x03,
            len: payload.len() as u8,
            data,
        })
    }

    /// Parses header byte + payload (one datagram of cflib's UDP link, one radio payload).
    pub fn from_bytes(bytes: &[u8]) -> Result<Packet, CrtpError> {
        let (&header, payload) = bytes.split_first().ok_or(CrtpError::Empty)?;
        Packet::new(header >> 4, header & 0x03, payload)
    }

    /// Header byte: `pppp00cc`.
    pub fn header(&self) -> u8 {
        (self.port << 4) | self.channel
    }

    /// Header byte followed by the payload.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(1 + self.len as usize);
        v.push(self.header());
        v.extend_from_slice(self.payload());
        v
    }

    /// Port, 0..=15.
    pub fn port(&self) -> u8 {
        self.port
    }

    /// Channel, 0..=3.
    pub fn channel(&self) -> u8 {
        self.channel
    }

    /// The payload.
    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

impl fmt::Debug for Packet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Packet({}/{} [", self.port, self.channel)?;
        for (k, b) in self.payload().iter().enumerate() {
            if k > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{b:02x}")?;
        }
        f.write_str("])")
    }
}

/// Builds a reply packet from pieces; anything past 30 bytes is cut (callers keep within it).
#[derive(Debug, Clone)]
pub struct Writer {
    port: u8,
    channel: u8,
    buf: Vec<u8>,
}

impl Writer {
    /// A reply to `port`/`channel`.
    pub fn new(port: u8, channel: u8) -> Self {
        Writer {
            port,
            channel,
            buf: Vec::with_capacity(MAX_PAYLOAD),
        }
    }

    /// Appends one byte.
    pub fn u8(mut self, v: u8) -> Self {
        self.buf.push(v);
        self
    }

    /// Appends a little-endian u16.
    pub fn u16(mut self, v: u16) -> Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// Appends a little-endian u32.
    pub fn u32(mut self, v: u32) -> Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// Appends a little-endian i32.
    pub fn i32(mut self, v: i32) -> Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// Appends raw bytes.
    pub fn bytes(mut self, v: &[u8]) -> Self {
        self.buf.extend_from_slice(v);
        self
    }

    /// The packet (payload cut at 30 bytes).
    pub fn build(mut self) -> Packet {
        self.buf.truncate(MAX_PAYLOAD);
        Packet::new(self.port, self.channel, &self.buf).expect("cut to 30 bytes")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_layout() {
        let p = Packet::new(port::LOG, 2, &[1, 2, 3]).unwrap();
        assert_eq!(p.header(), 0x52);
        assert_eq!(p.to_bytes(), vec![0x52, 1, 2, 3]);
        let q = Packet::from_bytes(&[0xF3, 9]).unwrap();
        assert_eq!((q.port(), q.channel(), q.payload()), (15, 3, &[9u8][..]));
        // Bits 2-3 (link flow control) are ignored on the way in.
        assert_eq!(Packet::from_bytes(&[0x5C]).unwrap().channel(), 0);
        assert_eq!(Packet::from_bytes(&[]), Err(CrtpError::Empty));
        assert_eq!(
            Packet::from_bytes(&[0; 32]),
            Err(CrtpError::TooLong { len: 31 })
        );
        assert_eq!(format!("{p:?}"), "Packet(5/2 [01 02 03])");
    }
}
